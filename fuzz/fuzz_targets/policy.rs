//! Fuzz target: `highmpc::learn::MlpPolicy::load` (safetensors) on arbitrary bytes, written to a
//! temporary file (the reader takes a path). The body is `highmpc_fuzz::policy` (see
//! `src/lib.rs`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    highmpc_fuzz::policy(data);
});
