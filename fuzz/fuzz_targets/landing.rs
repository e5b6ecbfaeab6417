//! The landing C ABI (suav_lander_create / extract / update / destroy, suav_softmax) on fuzzed
//! maps, depths, cameras, motions, parameters and lengths; see `bodies::landing`.
#![no_main]

#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| bodies::landing(data));
