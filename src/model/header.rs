//! A safetensors file read in two steps: the header first (names, dtypes, shapes, offsets, all
//! checked against the file's length), then only the tensors the caller asks for. Memory is the
//! header plus the tensors wanted, whatever else the file holds (a 6 GiB tensor the net does not
//! have is never read).
//!
//! The header's JSON and its offset rules are the `safetensors` crate's (`Metadata`); only the
//! reading is ours, because the crate's reader wants the whole file in memory.

use crate::error::ModelError;
use safetensors::tensor::{Dtype, Metadata, TensorInfo};
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};

/// Largest header accepted: real model headers are a few KiB; the crate's own cap is 100 MB.
pub const MAX_HEADER: u64 = 16 << 20;

/// The parsed header of a safetensors file.
#[derive(Clone, Debug)]
pub struct Header {
    /// `__metadata__`.
    pub metadata: BTreeMap<String, String>,
    /// Every tensor by name.
    pub tensors: BTreeMap<String, TensorInfo>,
    /// Offset of the data buffer in the file.
    data_start: u64,
}

fn format(e: impl std::fmt::Display) -> ModelError {
    ModelError::Format(e.to_string())
}

/// Reads and checks the header of a file of `file_len` bytes from its start.
pub fn read_header(r: &mut impl Read, file_len: u64) -> Result<Header, ModelError> {
    let mut n = [0u8; 8];
    r.read_exact(&mut n).map_err(|_| format(format!("{file_len} bytes: too short for a header")))?;
    let n = u64::from_le_bytes(n);
    if n.saturating_add(8) > file_len {
        return Err(format(format!("the header claims {n} bytes; the file has {file_len}")));
    }
    if n > MAX_HEADER {
        return Err(ModelError::TooBig { what: "the safetensors header", found: n, max: MAX_HEADER, of: "model file" });
    }
    let mut json = vec![0u8; n as usize];
    r.read_exact(&mut json).map_err(format)?;
    let meta: Metadata = serde_json::from_slice(&json).map_err(|e| format(format!("bad header: {e}")))?;
    let data_start = 8 + n;
    let data_len = meta.data_len() as u64;
    if data_start.checked_add(data_len) != Some(file_len) {
        return Err(format(format!(
            "the header describes {data_len} bytes of tensor data after {data_start} bytes of header; the file has {file_len} bytes"
        )));
    }
    let metadata = meta.metadata().clone().unwrap_or_default().into_iter().collect();
    let tensors = meta.tensors().into_iter().map(|(name, info)| (name, info.clone())).collect();
    Ok(Header { metadata, tensors, data_start })
}

impl Header {
    /// The raw bytes of one tensor (`info` from this header), read from `r`.
    pub fn read(&self, r: &mut (impl Read + Seek), info: &TensorInfo) -> Result<Vec<u8>, ModelError> {
        let (start, end) = info.data_offsets;
        r.seek(SeekFrom::Start(self.data_start + start as u64)).map_err(format)?;
        let mut data = Vec::new();
        data.try_reserve_exact(end - start).map_err(|_| format(format!("cannot allocate {} bytes for a tensor", end - start)))?;
        r.take((end - start) as u64).read_to_end(&mut data).map_err(format)?;
        if data.len() != end - start {
            return Err(format("the file ended inside a tensor (changed while read?)"));
        }
        Ok(data)
    }
}

/// Values of a float tensor widened to f32 (`None` for other dtypes).
pub fn widen(dtype: Dtype, data: &[u8]) -> Option<Vec<f32>> {
    Some(match dtype {
        Dtype::F32 => data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        Dtype::F16 => data.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        Dtype::BF16 => data.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        Dtype::F64 => data.chunks_exact(8).map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32).collect(),
        _ => return None,
    })
}
