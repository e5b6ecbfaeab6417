//! The C ABI's argument checks: configs, strides, lengths, null pointers, NaN inputs, destroyed
//! and double-destroyed handles, driven by the fuzzer. The harness keeps the C contract (every
//! buffer really holds what it claims), so anything the sanitizer or an assertion reports is the
//! engine's fault.
#![no_main]

#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| bodies::capi(data));
