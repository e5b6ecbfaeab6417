//! The environment variables an engine's configuration takes, read in this one place
//! ([`EngineConfig::from_env`], used by the CLI and the C ABI). The library never reads them
//! elsewhere: a Rust caller's `EngineConfig` means what it says, whatever the process's environment.

use super::EngineConfig;
use crate::alloc::MemoryLimit;
use crate::error::{Error, Result};
use crate::fast::{Isa, Winograd};
use crate::gpu::Tuning;

/// Every variable [`EngineConfig::from_env`] reads, with what it sets.
pub const VARIABLES: [(&str, &str); 6] = [
    ("SAFEUAV_ADAPTER", "adapter: index, part of its name, or cpu"),
    ("SAFEUAV_MEMORY_LIMIT", "memory_limit: bytes, or with a K/M/G suffix"),
    ("SAFEUAV_TILES", "tiles: PXxCO or PXxCOxWPX register tiles for every GPU conv"),
    ("SAFEUAV_TUNING_CACHE", "tuning: the cache file read (instead of the user's cache)"),
    ("SAFEUAV_CPU_ISA", "cpu_isa: avx512, avx2, neon or portable"),
    ("SAFEUAV_CPU_WINOGRAD", "winograd: all, auto or off"),
];

impl EngineConfig {
    /// The default configuration with what the process's environment sets ([`VARIABLES`]); an
    /// empty variable counts as unset, a malformed one is an error naming it.
    pub fn from_env() -> Result<EngineConfig> {
        Self::from_vars(|k| std::env::var(k).ok())
    }

    /// [`EngineConfig::from_env`] over any source of variables (tests give a map).
    pub fn from_vars(get: impl Fn(&str) -> Option<String>) -> Result<EngineConfig> {
        let var = |k: &str| get(k).filter(|v| !v.trim().is_empty());
        let mut c = EngineConfig { adapter: var("SAFEUAV_ADAPTER"), ..Default::default() };
        if let Some(v) = var("SAFEUAV_MEMORY_LIMIT") {
            c.memory_limit = Some(MemoryLimit { bytes: crate::alloc::limit_from_text(&v)?, from_env: true });
        }
        if let Some(v) = var("SAFEUAV_TILES") {
            c.tiles = Some(crate::gpu::tiles_from_text(&v)?);
        }
        if let Some(v) = var("SAFEUAV_TUNING_CACHE") {
            c.tuning = Tuning::Cached { cache: Some(v.into()) };
        }
        if let Some(v) = var("SAFEUAV_CPU_ISA") {
            let isa = Isa::from_name(v.trim())
                .ok_or_else(|| Error::InvalidArgument(format!("SAFEUAV_CPU_ISA must be avx512, avx2, neon or portable; found '{v}'")))?;
            c.cpu_isa = Some(isa);
        }
        if let Some(v) = var("SAFEUAV_CPU_WINOGRAD") {
            c.winograd = Winograd::from_name(v.trim())
                .ok_or_else(|| Error::InvalidArgument(format!("SAFEUAV_CPU_WINOGRAD must be all, auto or off; found '{v}'")))?;
        }
        Ok(c)
    }

    /// The tuning cache this configuration reads or writes: its own, else the user's.
    pub fn tuning_cache(&self) -> Option<std::path::PathBuf> {
        self.tuning.cache_path()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn with(vars: &[(&str, &str)]) -> Result<EngineConfig> {
        let map: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        EngineConfig::from_vars(|k| map.get(k).cloned())
    }

    #[test]
    fn each_variable_sets_its_field_and_empty_is_unset() {
        assert_eq!(with(&[]).unwrap(), EngineConfig::default());
        let empty: Vec<(&str, &str)> = VARIABLES.iter().map(|(k, _)| (*k, " ")).collect();
        assert_eq!(with(&empty).unwrap(), EngineConfig::default());
        let c = with(&[
            ("SAFEUAV_ADAPTER", "cpu"),
            ("SAFEUAV_MEMORY_LIMIT", "8M"),
            ("SAFEUAV_TILES", "8x8x16"),
            ("SAFEUAV_TUNING_CACHE", "/tmp/t.json"),
            ("SAFEUAV_CPU_ISA", "portable"),
            ("SAFEUAV_CPU_WINOGRAD", "off"),
        ])
        .unwrap();
        assert_eq!(c.adapter.as_deref(), Some("cpu"));
        assert_eq!(c.memory_limit, Some(MemoryLimit { bytes: 8 << 20, from_env: true }));
        assert_eq!(c.tiles, Some(crate::gpu::tiles_from_text("8x8x16").unwrap()));
        assert_eq!(c.tuning_cache().as_deref(), Some(std::path::Path::new("/tmp/t.json")));
        assert_eq!((c.cpu_isa, c.winograd), (Some(Isa::Portable), Winograd::Off));
    }

    #[test]
    fn a_malformed_variable_is_an_error_naming_it() {
        for (k, v) in
            [("SAFEUAV_MEMORY_LIMIT", "lots"), ("SAFEUAV_TILES", "8x7"), ("SAFEUAV_CPU_ISA", "sse9"), ("SAFEUAV_CPU_WINOGRAD", "sometimes")]
        {
            let e = with(&[(k, v)]).unwrap_err().to_string();
            assert!(e.contains(k) && e.contains(v), "{k}={v}: {e}");
        }
    }
}
