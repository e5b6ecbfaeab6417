//! Memory the engines may take, and allocation that fails with an error instead of aborting.
//!
//! Engines compute what they need from the plan before they allocate anything and compare it with
//! a limit: [`crate::EngineConfig::memory_limit`] (`SAFEUAV_MEMORY_LIMIT`, bytes or with a
//! `K`/`M`/`G` suffix, through `EngineConfig::from_env`), else the memory the system says is
//! available (`MemAvailable` on Linux).
//! Their buffers are then reserved with `try_reserve`, so an allocation the system refuses is
//! [`Error::TooLarge`] too, never an abort.

use crate::error::{Error, Result};

/// A limit and what it is, for messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Limit {
    /// Bytes.
    pub bytes: u64,
    /// Where it comes from.
    pub source: String,
}

/// Parses `123`, `64K`, `512M`, `2G` (binary units).
pub fn parse_bytes(s: &str) -> Option<u64> {
    let s = s.trim();
    let (digits, shift) = match s.char_indices().last()? {
        (i, 'k' | 'K') => (&s[..i], 10),
        (i, 'm' | 'M') => (&s[..i], 20),
        (i, 'g' | 'G') => (&s[..i], 30),
        _ => (s, 0),
    };
    digits.trim().parse::<u64>().ok()?.checked_mul(1 << shift)
}

/// Bytes of memory the system reports available now (`MemAvailable` of `/proc/meminfo`), where
/// it says.
pub fn available() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// The limit an engine is held to: `explicit` (with what set it, e.g. `SAFEUAV_MEMORY_LIMIT`
/// through [`crate::EngineConfig::from_env`]), else (with `available_too`, for host memory) what is
/// available; `None` where nothing says (then only the allocator can refuse).
pub fn limit(explicit: Option<MemoryLimit>, available_too: bool) -> Result<Option<Limit>> {
    if let Some(m) = explicit {
        let source = if m.from_env { "SAFEUAV_MEMORY_LIMIT" } else { "the engine's memory limit" };
        return Ok(Some(Limit { bytes: m.bytes, source: source.into() }));
    }
    Ok(available().filter(|_| available_too).map(|bytes| Limit { bytes, source: "the memory available (MemAvailable)".into() }))
}

/// A memory limit given to an engine ([`crate::EngineConfig::memory_limit`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryLimit {
    /// Bytes.
    pub bytes: u64,
    /// Set from `SAFEUAV_MEMORY_LIMIT` ([`crate::EngineConfig::from_env`]): errors name it.
    pub from_env: bool,
}

impl MemoryLimit {
    /// A limit set by the caller.
    pub fn bytes(bytes: u64) -> MemoryLimit {
        MemoryLimit { bytes, from_env: false }
    }
}

/// `SAFEUAV_MEMORY_LIMIT`'s value as bytes (an error naming the variable when it is not one).
pub fn limit_from_text(v: &str) -> Result<u64> {
    parse_bytes(v).ok_or_else(|| {
        Error::InvalidArgument(format!("SAFEUAV_MEMORY_LIMIT must be a byte count such as 536870912, 512M or 2G; found '{v}'"))
    })
}

/// `Ok` when `needed` bytes fit `limit`; else [`Error::TooLarge`] naming both.
pub fn check(what: impl FnOnce() -> String, needed: u64, limit: &Option<Limit>) -> Result<()> {
    match limit {
        Some(l) if needed > l.bytes => Err(Error::TooLarge { what: what(), needed, limit: l.bytes, limit_what: l.source.clone() }),
        _ => Ok(()),
    }
}

/// A vector of `len` default values, or [`Error::TooLarge`] when the allocator refuses it.
pub fn zeroed<T: Clone + Default>(len: usize, what: &str) -> Result<Vec<T>> {
    filled(len, T::default(), what)
}

/// A vector of `len` copies of `value`, or [`Error::TooLarge`] when the allocator refuses it
/// (`vec!` would abort the process instead).
pub fn filled<T: Clone>(len: usize, value: T, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    let needed = (len as u64).saturating_mul(std::mem::size_of::<T>() as u64);
    v.try_reserve_exact(len).map_err(|_| Error::TooLarge {
        what: what.to_string(),
        needed,
        limit: 0,
        limit_what: "what the allocator could give".into(),
    })?;
    v.resize(len, value);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_counts_parse_with_binary_suffixes() {
        assert_eq!(parse_bytes("1234"), Some(1234));
        assert_eq!(parse_bytes("64K"), Some(64 << 10));
        assert_eq!(parse_bytes(" 512m "), Some(512 << 20));
        assert_eq!(parse_bytes("2G"), Some(2 << 30));
        assert_eq!(parse_bytes("G"), None);
        assert_eq!(parse_bytes("-1"), None);
        assert_eq!(parse_bytes("99999999999999999999G"), None);
    }

    #[test]
    fn over_the_limit_is_an_error_naming_both_figures() {
        let limit = Some(Limit { bytes: 1 << 20, source: "a test".into() });
        assert!(check(|| "x".into(), 1 << 20, &limit).is_ok());
        let e = check(|| "the CPU engine".into(), 3 << 30, &limit).unwrap_err().to_string();
        assert!(e.contains("the CPU engine needs 3.0 GiB, more than a test (1.0 MiB)"), "{e}");
        assert!(zeroed::<f32>(usize::MAX / 2, "a huge buffer").is_err());
        assert_eq!(zeroed::<f32>(3, "three").unwrap(), [0.0; 3]);
    }
}
