//! Image decoding (PNG, JPEG) and the normalisation that feeds the net, on arbitrary bytes: a
//! decoded frame is resized to the net and normalised into finite values in [0, 1].
#![no_main]

#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| bodies::image(data));
