//! Shared by the criterion benches: seeded engines at the bench size.
#![allow(dead_code)]

use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Error, Model};

/// 240x320 (the paper's size) unless `SAFEUAV_BENCH_SIZE=HxW` says otherwise.
pub fn size() -> (usize, usize) {
    std::env::var("SAFEUAV_BENCH_SIZE").ok().map(|s| safeuav::net::parse_size(&s).expect("SAFEUAV_BENCH_SIZE=HxW")).unwrap_or((240, 320))
}

pub fn model(arch: Arch) -> Model {
    Model::seeded(ModelMeta::new(arch, Task::Depth, 3), 1, DType::F32).unwrap()
}

/// An engine, or `None` (with a note) when the backend has no device here.
pub fn engine(model: &Model, backend: Backend, batch: usize) -> Option<Engine> {
    let (height, width) = size();
    let config = EngineConfig { height, width, batch, backend, ..Default::default() };
    match Engine::new(model, &config) {
        Ok(e) => Some(e),
        Err(Error::NoDevice(why)) => {
            eprintln!("skipping {backend:?}: {why}");
            None
        }
        // e.g. Large at batch 8 needs 314 MB bindings, over lavapipe's 128 MiB.
        Err(Error::InvalidArgument(why)) => {
            eprintln!("skipping {backend:?} batch {batch}: {why}");
            None
        }
        Err(e) => panic!("{e}"),
    }
}
