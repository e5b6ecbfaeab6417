//! Per-adapter kernel tuning and its cache: which conv kernel each layer shape runs fastest with,
//! measured on the adapter (timestamp queries where it has them), kept in a JSON file keyed by
//! adapter, driver, precision and layer shape, as cuDNN's benchmark mode or burn's autotune do.
//!
//! The cache is advisory: a missing file is an empty cache, a corrupt or stale one (written for
//! other kernel sources) is ignored with a warning, never a failure, and a flight build can read it
//! without ever writing ([`Tuning::Cached`]).

use super::select::ConvKernel;
use super::sources as kernels;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How an engine uses tuning.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Tuning {
    /// No cache: each layer runs the adapter kind's default kernel.
    Off,
    /// Cached choices where the cache has them, defaults elsewhere; the file is never written.
    Cached {
        /// The cache file (`None`: [`default_cache_path`]).
        cache: Option<PathBuf>,
    },
    /// Layers the cache lacks are timed at engine build, within `budget` in all, and the choices
    /// written back to the cache.
    Tune {
        /// The cache file (`None`: [`default_cache_path`]).
        cache: Option<PathBuf>,
        /// Longest the timing may take; layers left when it runs out keep their defaults.
        budget: Duration,
    },
}

impl Default for Tuning {
    fn default() -> Self {
        Tuning::Cached { cache: None }
    }
}

impl Tuning {
    /// The cache file it uses, if any.
    pub fn cache_path(&self) -> Option<PathBuf> {
        match self {
            Tuning::Off => None,
            Tuning::Cached { cache } | Tuning::Tune { cache, .. } => cache.clone().or_else(default_cache_path),
        }
    }
}

/// The user's cache: `$XDG_CACHE_HOME/safeuav/tuning.json`, else `$HOME/.cache/safeuav/tuning.json`
/// (`None` without either; `SAFEUAV_TUNING_CACHE` is read by [`crate::EngineConfig::from_env`]).
pub fn default_cache_path() -> Option<PathBuf> {
    let env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    env("XDG_CACHE_HOME").map(|d| d.join("safeuav/tuning.json")).or_else(|| env("HOME").map(|d| d.join(".cache/safeuav/tuning.json")))
}

/// Where a layer's kernel came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// [`crate::EngineConfig::tiles`], [`crate::EngineConfig::block`] or `SAFEUAV_TILES`.
    Forced,
    /// The tuning cache.
    Cache,
    /// Timed at this build.
    Tuned,
    /// The adapter kind's default.
    Default,
}

/// The kernel of one conv layer and why.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerChoice {
    /// Plan index.
    pub layer: usize,
    /// Layer name.
    pub name: String,
    /// Shape as the cache keys it.
    pub shape: String,
    /// The kernel it runs.
    pub kernel: ConvKernel,
    /// Where the choice came from.
    pub source: Source,
    /// Seconds each candidate took when this build timed them (best of the repeats).
    pub timings: Vec<(ConvKernel, f64)>,
}

/// What tuning did at an engine build.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TuningReport {
    /// The cache file used (`None`: tuning off, or no cache location).
    pub cache: Option<PathBuf>,
    /// Whether the build timed layers and wrote their choices (`Some(Err)`: writing failed).
    pub saved: Option<std::result::Result<(), String>>,
    /// Conv layers left on their default kernel because the budget ran out.
    pub untimed: usize,
    /// Seconds spent timing.
    pub seconds: f64,
}

/// Format tag of the cache file.
const FORMAT: &str = "safeuav-tuning 1";
/// Largest cache file read: far more entries than any set of adapters and shapes makes.
const MAX_CACHE_BYTES: u64 = 8 << 20;

#[derive(Serialize, Deserialize)]
struct File {
    format: String,
    /// Hash of the conv kernel sources the timings were taken with.
    kernels: String,
    entries: Vec<Entry>,
}

#[derive(Clone, Serialize, Deserialize)]
struct Entry {
    adapter: String,
    precision: String,
    shape: String,
    kernel: String,
    seconds: f64,
}

/// Hash of the conv kernels' sources and of their declarations (written from the contract's
/// table, for every choice of vec4 bindings): a cache written for other kernels is stale.
pub fn kernels_hash() -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    for s in [kernels::CONV_COMMON, kernels::CONV, kernels::CONV_TILED, kernels::CONV_MATRIX] {
        h.update(s.as_bytes());
    }
    for flags in 0..8u8 {
        let flag = |bit: u8| ((flags >> bit) & 1).to_string();
        let subs = [("DST_VEC4", flag(0)), ("SKIP_VEC4", flag(1)), ("SUM_VEC4", flag(2))];
        // The table gives every flag it reads: an error here is a defect of the table, and the
        // hash then still changes with the message.
        let text = super::contract::CONV.declarations(&subs).unwrap_or_else(|e| e.to_string());
        h.update(text.as_bytes());
    }
    h.finalize().iter().take(8).map(|b| format!("{b:02x}")).collect()
}

/// The cache in memory: `(adapter, precision, shape) -> (kernel, seconds)`.
#[derive(Default)]
pub struct Cache {
    path: Option<PathBuf>,
    entries: BTreeMap<(String, String, String), (ConvKernel, f64)>,
    /// Whether this build added entries (the file is written only then).
    changed: bool,
    /// Why the file at `path` is not a tuning cache, when it exists and is not one: it is then
    /// never replaced (it may be a model, a picture, anyone's file).
    foreign: Option<String>,
}

impl Cache {
    /// Reads `path` (`None`: an empty cache that is never written). Problems are pushed to
    /// `warnings` and leave the cache empty (or without the bad entries).
    pub fn load(path: Option<PathBuf>, warnings: &mut Vec<String>) -> Cache {
        let mut cache = Cache { path: path.clone(), ..Default::default() };
        let Some(path) = path else {
            return cache;
        };
        let bytes = match crate::files::read_limited(&path, MAX_CACHE_BYTES) {
            Ok(b) => b,
            Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => return cache,
            Err(e) => {
                warnings.push(format!("tuning cache ignored: {e}"));
                cache.foreign = Some(e.to_string());
                return cache;
            }
        };
        let file: File = match serde_json::from_slice(&bytes) {
            Ok(f) => f,
            Err(e) => {
                warnings.push(format!("tuning cache {} ignored: not a tuning cache ({e}); it will not be replaced", path.display()));
                cache.foreign = Some(format!("not a tuning cache ({e})"));
                return cache;
            }
        };
        if file.format != FORMAT {
            warnings.push(format!("tuning cache {} ignored: format '{}', expected '{FORMAT}'", path.display(), file.format));
            return cache;
        }
        let hash = kernels_hash();
        if file.kernels != hash {
            warnings.push(format!(
                "tuning cache {} ignored: stale (timed with kernels {}, these are {hash}); run `safeuav tune` again",
                path.display(),
                file.kernels
            ));
            return cache;
        }
        for e in file.entries {
            match e.kernel.parse::<ConvKernel>() {
                Ok(k) if e.seconds.is_finite() && e.seconds >= 0.0 => {
                    cache.entries.insert((e.adapter, e.precision, e.shape), (k, e.seconds));
                }
                _ => warnings.push(format!(
                    "tuning cache {}: entry for '{}' ignored (kernel '{}', {} s)",
                    path.display(),
                    e.shape,
                    e.kernel,
                    e.seconds
                )),
            }
        }
        cache
    }

    /// The file it reads and writes.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The cached kernel for a layer shape on an adapter at a precision.
    pub fn get(&self, adapter: &str, precision: &str, shape: &str) -> Option<ConvKernel> {
        self.entries.get(&(adapter.into(), precision.into(), shape.into())).map(|e| e.0)
    }

    /// Records a choice.
    pub fn put(&mut self, adapter: &str, precision: &str, shape: &str, kernel: ConvKernel, seconds: f64) {
        self.entries.insert((adapter.into(), precision.into(), shape.into()), (kernel, seconds));
        self.changed = true;
    }

    /// Writes the cache back atomically if anything was added (creating its folder).
    pub fn save(&self) -> Result<()> {
        let (Some(path), true) = (&self.path, self.changed) else {
            return Ok(());
        };
        if let Some(why) = &self.foreign {
            return Err(Error::InvalidArgument(format!(
                "tuning cache {}: the file there is {why}: not replaced (a tuning cache is only ever replaced by a tuning cache); give another path",
                path.display()
            )));
        }
        let entries = self
            .entries
            .iter()
            .map(|((adapter, precision, shape), (k, s))| Entry {
                adapter: adapter.clone(),
                precision: precision.clone(),
                shape: shape.clone(),
                kernel: k.to_string(),
                seconds: *s,
            })
            .collect();
        let file = File { format: FORMAT.into(), kernels: kernels_hash(), entries };
        let json = serde_json::to_vec_pretty(&file).map_err(|e| Error::InvalidArgument(format!("tuning cache: {e}")))?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        crate::files::write_atomic(path, &json)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file that is not a tuning cache (a model, a picture) is never replaced by one; a cache is.
    #[test]
    fn only_a_tuning_cache_is_replaced_by_one() {
        let d = std::env::temp_dir().join(format!("safeuav-tuning-foreign-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let kernel: ConvKernel = "register-px8co8-w16n16".parse().unwrap();
        for (name, bytes) in
            [("model.safetensors", &b"\x08\x00\x00\x00\x00\x00\x00\x00{}      "[..]), ("frame.png", &b"\x89PNG\r\n\x1a\nrest"[..])]
        {
            let path = d.join(name);
            std::fs::write(&path, bytes).unwrap();
            let mut warnings = vec![];
            let mut cache = Cache::load(Some(path.clone()), &mut warnings);
            assert!(warnings.iter().any(|w| w.contains("will not be replaced")), "{warnings:?}");
            cache.put("lavapipe", "f32", "conv 3x3", kernel, 1e-3);
            let e = cache.save().unwrap_err().to_string();
            assert!(e.contains("only ever replaced by a tuning cache"), "{e}");
            assert_eq!(std::fs::read(&path).unwrap(), bytes, "{name} was replaced");
        }
        let path = d.join("tuning.json");
        let mut cache = Cache::load(Some(path.clone()), &mut vec![]);
        cache.put("lavapipe", "f32", "conv 3x3", kernel, 1e-3);
        cache.save().unwrap();
        let mut again = Cache::load(Some(path.clone()), &mut vec![]);
        assert_eq!(again.get("lavapipe", "f32", "conv 3x3"), Some(kernel));
        again.put("lavapipe", "f32", "conv 1x1", kernel, 2e-3);
        again.save().unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }
}
