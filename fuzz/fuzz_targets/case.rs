//! Fuzz target: `highmpc::task::Case::parse` (the JSON of `highmpc solve --case`) on
//! arbitrary bytes. The body is `highmpc_fuzz::case` (see `src/lib.rs`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    highmpc_fuzz::case(data);
});
