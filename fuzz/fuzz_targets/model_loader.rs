//! The safetensors model loader on arbitrary bytes: an error value or a valid model, never a
//! panic, an abort or an allocation beyond the net (libFuzzer's -malloc_limit_mb catches those).
#![no_main]

#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| bodies::model_loader(data));
