//! Errors as values: every failure the engine can meet has a variant that says what was expected and
//! what was found, so flight software can log it and the CLI can print it and exit non-zero.

use std::path::PathBuf;

/// Any failure of the engine, its model files or its CLI.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A net configuration (arch, channels, size, batch) outside what the nets support.
    #[error("invalid net configuration: {0}")]
    Config(#[from] ConfigError),
    /// A model file that does not match what it claims to be.
    #[error("model file {path}: {error}")]
    Model {
        /// The file (or `<memory>` for a model held in memory).
        path: String,
        /// What is wrong with it.
        error: ModelError,
    },
    /// A file that could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// An image that could not be decoded or does not fit the model.
    #[error("image {path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A caller's buffer or option that does not fit the engine (unsupported option, bad value).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// A caller's buffer of the wrong length (an engine's input, output, class map or tensor; a C
    /// caller's array).
    #[error("invalid argument: {what} buffer: expected {expected} {unit}, found {found}")]
    BufferLength {
        /// Which buffer: `input`, `rgb8 input`, `output`, `class map`, `tensor`, or the C argument's name.
        what: String,
        /// What it counts: `f32 elements` or `bytes`.
        unit: &'static str,
        /// The length the engine needs.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// No GPU adapter could be found or opened.
    #[error("no GPU device: {0}")]
    NoDevice(String),
    /// The GPU failed while running (device lost, validation error).
    #[error("GPU error: {0}")]
    Gpu(String),
    /// A NaN or infinity in a caller's input, inside the net (an activation that overflowed, e.g.
    /// beyond f16's range) or in its output. The run's output is poisoned so that it cannot be
    /// mistaken for a result: every f32 output value is NaN and every class is
    /// [`crate::frame::CLASS_UNKNOWN`], never H.
    #[error("numerical fault: {count} non-finite value(s) in {place}; the output is not usable")]
    NonFinite {
        /// Where: `input (...)`, `layer 'up3_tr' and later layers`, `output`.
        place: String,
        /// How many values (GPU: how many stores of 4 values) were not finite.
        count: usize,
    },
    /// Memory (host or device) or a device limit that the engine would need beyond what is allowed
    /// or available; checked before anything is allocated.
    #[error("{what} needs {}, more than {limit_what} ({})", Bytes(*.needed), Bytes(*.limit))]
    TooLarge {
        /// What needs it, e.g. `the CPU engine for large 3->1 at 4096x4096, batch 1`.
        what: String,
        /// Bytes needed.
        needed: u64,
        /// The limit it exceeds.
        limit: u64,
        /// What the limit is, e.g. `the memory available (MemAvailable)`.
        limit_what: String,
    },
}

/// A byte count printed in the unit that reads best (`812 KiB`, `45.2 GiB`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bytes(pub u64);

impl std::fmt::Display for Bytes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let b = self.0 as f64;
        match self.0 {
            n if n < 1 << 10 => write!(f, "{n} bytes"),
            n if n < 1 << 20 => write!(f, "{:.0} KiB", b / 1024.0),
            n if n < 1 << 30 => write!(f, "{:.1} MiB", b / (1u64 << 20) as f64),
            _ => write!(f, "{:.1} GiB", b / (1u64 << 30) as f64),
        }
    }
}

/// A net configuration the plan cannot be built for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// Height or width is not a positive multiple of 8 (the nets halve the map three times).
    #[error("{dim} must be a positive multiple of 8, found {found}")]
    SizeNotMultipleOf8 {
        /// `height` or `width`.
        dim: &'static str,
        /// The value given.
        found: usize,
    },
    /// A size, batch or pixel count beyond what the engine plans for.
    #[error("{what} must be at most {max}, found {found}")]
    TooLarge {
        /// What was too large.
        what: &'static str,
        /// The largest accepted value.
        max: usize,
        /// The value given.
        found: usize,
    },
    /// A channel count or batch outside its supported range.
    #[error("{what} must be in {min}..={max}, found {found}")]
    OutOfRange {
        /// What was out of range.
        what: &'static str,
        /// The smallest accepted value.
        min: usize,
        /// The largest accepted value.
        max: usize,
        /// The value given.
        found: usize,
    },
    /// An unknown name for an enumerated option (arch, task, ...).
    #[error("unknown {what} '{found}', expected one of: {expected}")]
    UnknownName {
        /// The option.
        what: &'static str,
        /// The accepted names.
        expected: &'static str,
        /// The name given.
        found: String,
    },
    /// A size string that is not `HxW`.
    #[error("size must be HxW (e.g. 240x320), found '{0}'")]
    BadSize(String),
}

/// What is wrong with a model file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// Not a readable safetensors file (truncated, corrupted header, offsets out of range).
    #[error("not a valid safetensors file: {0}")]
    Format(String),
    /// A checkpoint that cannot be read, or holds no SafeUAV net.
    #[error("{0}")]
    Checkpoint(String),
    /// A tensor the net needs is not in the file.
    #[error("missing tensor '{name}' (expected shape {expected:?})")]
    MissingTensor {
        /// state_dict name.
        name: String,
        /// The shape the net needs.
        expected: Vec<usize>,
    },
    /// A tensor the net does not have.
    #[error("unexpected tensor '{name}' with shape {found:?}: the {arch} net has no such parameter")]
    UnexpectedTensor {
        /// state_dict name.
        name: String,
        /// Its shape in the file.
        found: Vec<usize>,
        /// The net named by the metadata.
        arch: String,
    },
    /// A tensor with the wrong shape.
    #[error("tensor '{name}': expected shape {expected:?}, found {found:?}")]
    ShapeMismatch {
        /// state_dict name.
        name: String,
        /// The shape the net needs.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// A tensor stored in a dtype other than f32 or f16.
    #[error("tensor '{name}': expected dtype F32 or F16, found {found}")]
    UnsupportedDtype {
        /// state_dict name.
        name: String,
        /// The dtype in the file.
        found: String,
    },
    /// A NaN or infinite parameter.
    #[error("tensor '{name}': value {value} at flat index {index} is not finite")]
    NonFinite {
        /// state_dict name.
        name: String,
        /// Flat (row-major) index of the first bad value.
        index: usize,
        /// The value (NaN or +-inf).
        value: f32,
    },
    /// A required metadata key is absent.
    #[error("missing metadata key '{key}' ({expected})")]
    MissingMetadata {
        /// The key.
        key: &'static str,
        /// What it should hold.
        expected: &'static str,
    },
    /// A value the file can hold but the engine cannot use at the precision asked for (e.g. a
    /// weight beyond f16's range when converting to or running at f16).
    #[error("tensor '{name}': value {value} at flat index {index} is beyond {dtype}'s range (largest finite magnitude {max})")]
    OutOfRange {
        /// state_dict name.
        name: String,
        /// Flat (row-major) index of the first such value.
        index: usize,
        /// The value.
        value: f32,
        /// The narrower type, `f16`.
        dtype: &'static str,
        /// Its largest finite magnitude.
        max: f32,
    },
    /// A file or header beyond what a model file or checkpoint can sensibly be.
    #[error("{what} is {found} bytes, more than the {max} bytes a {of} may take")]
    TooBig {
        /// What: `the file`, `the safetensors header`.
        what: &'static str,
        /// Its size.
        found: u64,
        /// The cap.
        max: u64,
        /// `model file`, `checkpoint`.
        of: &'static str,
    },
    /// A metadata value that cannot be parsed or contradicts another.
    #[error("metadata '{key}': expected {expected}, found '{found}'")]
    BadMetadata {
        /// The key.
        key: String,
        /// What it should hold.
        expected: String,
        /// What it holds.
        found: String,
    },
}

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Whether a run that fails with it poisons its output: every failure but an argument the
    /// engine refused before touching anything.
    pub fn poisons(&self) -> bool {
        !matches!(self, Error::InvalidArgument(_) | Error::BufferLength { .. } | Error::Config(_))
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}
