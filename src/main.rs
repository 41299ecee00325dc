//! The `highmpc` command line.

#![allow(clippy::needless_range_loop)]

mod cli;

use clap::Parser;

fn main() {
    // Output piped into `head` and closed: end quietly, as Unix tools do, rather than panic in
    // `println!` (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: restoring the default action of a signal, before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        // One line naming what is wrong; exit code 2 for bad input, 1 otherwise.
        eprintln!("error: {}", e.message);
        std::process::exit(e.code);
    }
}
