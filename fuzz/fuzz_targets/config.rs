//! Fuzz target: `highmpc::config::Config::from_toml_str` (the TOML configuration) on arbitrary
//! bytes. The body is `highmpc_fuzz::config` (see `src/lib.rs`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    highmpc_fuzz::config(data);
});
