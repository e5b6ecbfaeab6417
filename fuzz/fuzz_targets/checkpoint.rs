//! The checkpoint importer (safetensors, PyTorch zip and legacy pickles) and the conversion that
//! follows it, on arbitrary bytes: errors, never panics or unbounded allocation.
#![no_main]

#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| bodies::checkpoint(data));
