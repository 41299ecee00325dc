//! The `highmpc` command line.

#![allow(clippy::needless_range_loop)]

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        // One line naming what is wrong; exit code 2 for bad input, 1 otherwise.
        eprintln!("error: {}", e.message);
        std::process::exit(e.code);
    }
}
