//! Numbers every layer of the crate shares: the precision an engine runs at, the element type a
//! tensor is stored in, and the checks on both (buffer lengths, non-finite values, f16's range).
//!
//! It sits below the backends so that `cpu`, `gpu` and `engine` depend on it rather than on one
//! another.

use crate::error::{ConfigError, Error, Result};
use std::str::FromStr;

/// Arithmetic of the GPU kernels. The CPU reference is always f32.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Precision {
    /// f32 storage and arithmetic.
    #[default]
    F32,
    /// f16 storage of weights and activations, f32 accumulation (needs SHADER_F16).
    F16,
}

impl Precision {
    /// `f32` or `f16`.
    pub fn name(self) -> &'static str {
        self.storage().name()
    }

    /// The element type weights and most activations are stored in at this precision.
    pub fn storage(self) -> DType {
        match self {
            Precision::F32 => DType::F32,
            Precision::F16 => DType::F16,
        }
    }
}

impl FromStr for Precision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "f32" => Ok(Precision::F32),
            "f16" => Ok(Precision::F16),
            _ => Err(Error::InvalidArgument(format!("precision must be f32 or f16, found '{s}'"))),
        }
    }
}

/// Element type of a stored tensor: in a model file, or in a GPU buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    /// 32-bit float.
    F32,
    /// 16-bit float (IEEE half).
    F16,
}

impl DType {
    /// `f32` or `f16` (also the WGSL scalar type).
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F16 => "f16",
        }
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 => 2,
        }
    }

    /// Largest finite magnitude it holds.
    pub fn max(self) -> f32 {
        match self {
            DType::F32 => f32::MAX,
            DType::F16 => F16_MAX,
        }
    }
}

impl FromStr for DType {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        match s {
            "f32" => Ok(DType::F32),
            "f16" => Ok(DType::F16),
            _ => Err(ConfigError::UnknownName { what: "dtype", expected: "f32, f16", found: s.into() }),
        }
    }
}

/// Largest finite f16 value: beyond it a value stored as f16 becomes infinite.
pub const F16_MAX: f32 = 65504.0;

/// `Ok` when a caller's buffer holds exactly `expected` elements (`unit` names them in the error,
/// e.g. `f32 elements` or `bytes`).
pub fn check_len(what: &str, unit: &'static str, found: usize, expected: usize) -> Result<()> {
    if found == expected {
        Ok(())
    } else {
        Err(Error::BufferLength { what: what.into(), unit, expected, found })
    }
}

/// How many values are NaN or infinite, and the first of them `(index, value)`.
pub fn non_finite(values: &[f32]) -> Option<(usize, usize, f32)> {
    let mut first = None;
    let mut count = 0;
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            count += 1;
            first.get_or_insert((i, v));
        }
    }
    first.map(|(i, v)| (count, i, v))
}

/// Ends a CPU run: a fault some layer counted (`(its name, the count)`), else any non-finite value in
/// `output`, makes the run an [`Error::NonFinite`] naming where, with `output` all NaN.
pub(crate) fn settle_output(output: &mut [f32], layer_fault: Option<(&str, usize)>) -> Result<()> {
    let fault = match (layer_fault, non_finite(output)) {
        (Some((layer, count)), _) => Some((format!("layer '{layer}' (the first of the layers that computed one)"), count)),
        (None, Some((count, index, value))) => Some((format!("output (first: {value} at element {index})"), count)),
        (None, None) => None,
    };
    match fault {
        None => Ok(()),
        Some((place, count)) => {
            output.fill(f32::NAN);
            Err(Error::NonFinite { place, count })
        }
    }
}

/// An error when `values` (a caller's input) hold a NaN or an infinity: the nets would turn them
/// into plausible-looking numbers (ReLU maps NaN to 0), so they are refused before a run.
pub fn check_finite_input(what: &str, values: &[f32]) -> Result<()> {
    match non_finite(values) {
        None => Ok(()),
        Some((count, index, value)) => Err(Error::NonFinite { place: format!("{what} (first: {value} at element {index})"), count }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_counts_and_finds_the_first() {
        assert_eq!(non_finite(&[1.0, 2.0]), None);
        let (count, index, value) = non_finite(&[1.0, f32::INFINITY, f32::NAN, 3.0]).unwrap();
        assert_eq!((count, index), (2, 1));
        assert!(value.is_infinite());
        assert!(matches!(check_finite_input("input", &[f32::NAN]), Err(Error::NonFinite { count: 1, .. })));
    }

    #[test]
    fn names_parse_back() {
        for p in [Precision::F32, Precision::F16] {
            assert_eq!(p.name().parse::<Precision>().unwrap(), p);
            assert_eq!(p.name().parse::<DType>().unwrap(), p.storage());
        }
        assert!("f64".parse::<DType>().is_err());
        assert_eq!(half::f16::MAX.to_f32(), F16_MAX);
    }
}
