//! Shared by the integration tests: the PyTorch fixtures and the seeded models they were made with.
#![allow(dead_code)]

use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Model};
use std::collections::BTreeMap;

/// One safetensors fixture file: tensors by name, plus its metadata.
pub struct Fixtures {
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    pub meta: BTreeMap<String, String>,
}

impl Fixtures {
    pub fn load(file: &str) -> Fixtures {
        let path = format!("{}/tests/fixtures/{file}", env!("CARGO_MANIFEST_DIR"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap_or_default().into_iter().collect();
        let tensors = st
            .tensors()
            .into_iter()
            .map(|(name, v)| {
                let values = v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
                (name, (v.shape().to_vec(), values))
            })
            .collect();
        Fixtures { tensors, meta }
    }

    pub fn get(&self, name: &str) -> &(Vec<usize>, Vec<f32>) {
        self.tensors.get(name).unwrap_or_else(|| panic!("fixture tensor {name} missing"))
    }

    pub fn try_get(&self, name: &str) -> Option<&(Vec<usize>, Vec<f32>)> {
        self.tensors.get(name)
    }

    /// Cases: metadata entries whose value is `key=value;...`, parsed.
    pub fn cases(&self) -> Vec<(String, BTreeMap<String, String>)> {
        self.meta
            .iter()
            .filter(|(_, v)| v.contains('='))
            .map(|(k, v)| {
                let fields = v.split(';').filter_map(|kv| kv.split_once('=')).map(|(a, b)| (a.to_string(), b.to_string())).collect();
                (k.clone(), fields)
            })
            .collect()
    }
}

/// A whole-net fixture case.
pub struct NetCase {
    pub name: String,
    pub arch: Arch,
    pub cin: usize,
    pub cout: usize,
    pub height: usize,
    pub width: usize,
    pub batch: usize,
    pub seed: u64,
    pub input: Vec<f32>,
    pub output: Vec<f32>,
}

impl NetCase {
    /// The seeded model the fixture's PyTorch weights were generated from.
    pub fn model(&self) -> Model {
        let task = if self.cout == 1 { Task::Depth } else { Task::Hvo };
        Model::seeded(ModelMeta::new(self.arch, task, self.cin), self.seed, DType::F32).unwrap()
    }
}

pub fn net_cases() -> Vec<NetCase> {
    let fx = Fixtures::load("nets.safetensors");
    fx.cases()
        .into_iter()
        .map(|(name, f)| {
            let n = |k: &str| f[k].parse::<usize>().unwrap();
            NetCase {
                arch: f["arch"].parse().unwrap(),
                cin: n("cin"),
                cout: n("cout"),
                height: n("height"),
                width: n("width"),
                batch: n("batch"),
                seed: f["seed"].parse().unwrap(),
                input: fx.get(&format!("{name}/input")).1.clone(),
                output: fx.get(&format!("{name}/output")).1.clone(),
                name,
            }
        })
        .collect()
}
