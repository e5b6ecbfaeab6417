//! Shared by the integration tests: the PyTorch fixtures and the seeded models they were made with.
#![allow(dead_code)]

use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Engine, EngineConfig, Error, Model};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Says that the running test skips (part of) its case, and why. The line goes straight to the
/// terminal, past libtest's capture of `eprintln!` (which hides a passing test's output, so a skip
/// would read as a plain "ok"), and into `target/tmp/skipped.txt`, which `.ci/run` prints after
/// the tests. A skip CI must not allow is an assertion under its `SAFEUAV_REQUIRE_*` variable.
pub fn skipped(why: impl std::fmt::Display) {
    use std::io::Write;
    let binary = std::env::args().next().map_or_else(String::new, |p| {
        let stem = Path::new(&p).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        // Cargo names test binaries `<name>-<hash>`.
        stem.rsplit_once('-').map_or(stem.clone(), |(name, _)| name.to_string())
    });
    let test = std::thread::current().name().unwrap_or("main").to_string();
    let line = format!("skipped: {binary}::{test}: {why}\n");
    let _ = std::io::stderr().write_all(line.as_bytes());
    let ledger = Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped.txt");
    if let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(ledger) {
        let _ = f.write_all(line.as_bytes());
    }
}

/// A fresh, empty scratch folder for one test: `<tmp>/safeuav-<area>-<name>-<pid>` (the area
/// keeps the modules of the one test binary apart, the pid two runs).
pub fn scratch(area: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("safeuav-{area}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    dir
}

/// The engine, or `None` (the test is skipped, saying why) when no GPU adapter exists and
/// `SAFEUAV_REQUIRE_GPU` is not `1`; any other error fails the test.
pub fn engine_or_skip(model: &Model, config: &EngineConfig) -> Option<Engine> {
    match Engine::new(model, config) {
        Ok(e) => Some(e),
        Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
            skipped(format_args!("no GPU adapter ({why})"));
            None
        }
        Err(e) => panic!("{e}"),
    }
}

/// The adapter's cooperative-matrix units, or `None` (the test is skipped, saying why) where it has
/// none; tools/lavapipe-next/run.sh sets `SAFEUAV_REQUIRE_MATRIX=1`, where that fails the test.
#[cfg(feature = "gpu")]
pub fn matrix_unit_or_skip(gpu: &safeuav::gpu::Gpu) -> Option<safeuav::gpu::MatrixUnit> {
    if gpu.matrix.is_none() {
        assert!(std::env::var("SAFEUAV_REQUIRE_MATRIX").as_deref() != Ok("1"), "{}: no cooperative matrices", gpu.info.name);
        skipped(format_args!("{} has no cooperative matrices wgpu maps", gpu.info.name));
    }
    gpu.matrix
}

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

use safeuav::model::ConvWeights;
use safeuav::net::{Epilogue, Layer, NetConfig, Op, Plan, Slice, TensorSpec};

/// One op fixture as a one-layer plan, so the engines' own runners (store epilogue included) run it.
pub struct OpCase {
    pub name: String,
    pub plan: Plan,
    pub weights: Vec<Option<ConvWeights>>,
    /// Tensor id and values of the skip input (transposed conv with pad-then-add).
    pub skip: Option<(usize, Vec<f32>)>,
    pub input: Vec<f32>,
    pub output: Vec<f32>,
}

pub fn op_cases() -> Vec<OpCase> {
    let fx = Fixtures::load("ops.safetensors");
    fx.cases()
        .into_iter()
        .map(|(name, f)| {
            let (xs, x) = fx.get(&format!("{name}/input"));
            let (ys, y) = fx.get(&format!("{name}/output"));
            let (n, h, w, cin) = (xs[0], xs[1], xs[2], xs[3]);
            let (oh, ow, cout) = (ys[1], ys[2], ys[3]);
            let p = |k: &str| f[k].parse::<usize>().unwrap();
            let params = || (fx.get(&format!("{name}/weight")).1.clone(), fx.get(&format!("{name}/bias")).1.clone());
            let (op, relu, weights) = match f["op"].as_str() {
                "conv" => {
                    let (wt, b) = params();
                    (
                        Op::Conv3x3 { stride: p("stride"), dilation: p("dilation") },
                        p("relu") == 1,
                        Some(ConvWeights::from_conv(&wt, &b, cin, cout, 3)),
                    )
                }
                "convT" => {
                    let (wt, b) = params();
                    (Op::ConvTranspose3x3 { padding: p("padding") }, true, Some(ConvWeights::from_transposed(&wt, &b, cin, cout, 3)))
                }
                "head" => {
                    let (wt, b) = params();
                    (Op::Conv1x1, false, Some(ConvWeights::from_conv(&wt, &b, cin, cout, 1)))
                }
                "maxpool" => (Op::MaxPool2x2, false, None),
                other => panic!("{name}: unknown op {other}"),
            };
            let spec = |name: &str, channels, height, width| TensorSpec { name: name.into(), channels, height, width };
            let mut tensors = vec![spec("input", cin, h, w), spec("output", cout, oh, ow)];
            let skip = fx.try_get(&format!("{name}/skip")).map(|(_, s)| {
                tensors.push(spec("skip", cout, oh, ow));
                (2, s.clone())
            });
            let epilogue = Epilogue { relu, add: skip.as_ref().map(|_| Slice { tensor: 2, offset: 0, channels: cout }), sum_into: None };
            let layer = Layer {
                name: name.clone(),
                op,
                input: Slice { tensor: 0, offset: 0, channels: cin },
                output: Slice { tensor: 1, offset: 0, channels: cout },
                epilogue,
                params: None,
                in_size: (h, w),
                out_size: (oh, ow),
            };
            let config = NetConfig { arch: Arch::Small, in_channels: cin, out_channels: cout, height: h, width: w, batch: n };
            let plan = Plan { config, tensors, layers: vec![layer], input: 0, output: 1 };
            OpCase { name, plan, weights: vec![weights], skip, input: x.clone(), output: y.clone() }
        })
        .collect()
}
