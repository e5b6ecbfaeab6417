//! The `__metadata__` of a model file: what the weights alone cannot say (DESIGN.md §4).

use crate::error::{ConfigError, ModelError};
use crate::net::Arch;
use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

/// `FromStr` from the names each value's `name()` gives, as model files and the CLI spell them.
macro_rules! names {
    ($ty:ident, $what:literal, $($name:literal => $v:expr),+) => {
        impl FromStr for $ty {
            type Err = ConfigError;
            fn from_str(s: &str) -> Result<Self, ConfigError> {
                match s {
                    $($name => Ok($v),)+
                    _ => Err(ConfigError::UnknownName { what: $what, expected: concat!($($name, " "),+), found: s.into() }),
                }
            }
        }
    };
}

names!(Task, "task", "depth" => Task::Depth, "hvo" => Task::Hvo, "hazard" => Task::Hazard);
names!(ColorOrder, "color order", "rgb" => ColorOrder::Rgb, "bgr" => ColorOrder::Bgr);
names!(Normalize, "normalization", "div255" => Normalize::Div255, "minmax-frame" => Normalize::MinMaxFrame);
names!(InputMap, "input map", "rgb" => InputMap::Rgb, "gray" => InputMap::Gray, "depth" => InputMap::Depth, "hvo" => InputMap::Hvo);

/// Temperatures a model may declare.
pub const MIN_TEMPERATURE: f32 = 0.05;
/// See [`MIN_TEMPERATURE`].
pub const MAX_TEMPERATURE: f32 = 20.0;

/// The softmax temperature of a model's probabilities (1 when it declares none).
pub fn temperature(meta: &ModelMeta) -> f32 {
    meta.temperature.unwrap_or(1.0)
}

/// Format version this engine writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// What the net predicts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    /// Depth regression, one channel, in units of `depth_scale` metres.
    Depth,
    /// Per-pixel logits of H(orizontal), V(ertical), O(ther).
    Hvo,
    /// Per-pixel logits of where not to land whatever the geometry: [`HAZARD_CLASSES`] (other,
    /// water, avoid). H says a surface is level; this says what it is.
    Hazard,
}

/// The classes of a hazard (no-land) model, in output order: 0 `other` (nothing against landing
/// there), 1 `water` (lakes, rivers, sea), 2 `avoid` (roads, rail, vehicles, people).
pub const HAZARD_CLASSES: [&str; 3] = ["other", "water", "avoid"];

impl Task {
    /// The name used in model files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Task::Depth => "depth",
            Task::Hvo => "hvo",
            Task::Hazard => "hazard",
        }
    }
    /// Output channels the task needs.
    pub fn out_channels(self) -> usize {
        match self {
            Task::Depth => 1,
            Task::Hvo | Task::Hazard => 3,
        }
    }
    /// Whether its output is per-pixel class logits (HVO, hazard).
    pub fn is_classes(self) -> bool {
        self != Task::Depth
    }
}

/// Channel order of the RGB planes the model was trained on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorOrder {
    /// Red, green, blue.
    Rgb,
    /// Blue, green, red (OpenCV frames).
    Bgr,
}

/// How a frame's 8-bit values become the net's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Normalize {
    /// `x / 255` (training).
    Div255,
    /// `(x - min) / (max - min)` over the whole frame (the live-camera script).
    MinMaxFrame,
}

/// The maps that make up the input channels, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputMap {
    /// Three colour channels.
    Rgb,
    /// One grey channel.
    Gray,
    /// One depth map (e.g. a first-stage net's output).
    Depth,
    /// Three HVO maps.
    Hvo,
}

impl InputMap {
    /// Parses `safeuav.inputs` (e.g. `rgb,depth`).
    pub fn parse_list(s: &str) -> Result<Vec<InputMap>, ModelError> {
        s.split(',').map(|m| m.trim().parse().map_err(|_| bad("safeuav.inputs", "maps from rgb, gray, depth, hvo", s))).collect()
    }

    /// Its name in `safeuav.inputs`.
    pub fn name(self) -> &'static str {
        match self {
            InputMap::Rgb => "rgb",
            InputMap::Gray => "gray",
            InputMap::Depth => "depth",
            InputMap::Hvo => "hvo",
        }
    }
    /// Channels it takes.
    pub fn channels(self) -> usize {
        match self {
            InputMap::Rgb | InputMap::Hvo => 3,
            InputMap::Gray | InputMap::Depth => 1,
        }
    }
}

/// Everything a model file declares besides its tensors.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelMeta {
    /// Which net.
    pub arch: Arch,
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// What it predicts.
    pub task: Task,
    /// The maps that make up the input channels.
    pub inputs: Vec<InputMap>,
    /// Colour order of the RGB input.
    pub color_order: ColorOrder,
    /// Normalisation of 8-bit frames.
    pub normalize: Normalize,
    /// Metres per output unit (depth models).
    pub depth_scale: Option<f32>,
    /// Softmax temperature fitted on validation frames (`safeuav calibrate`): probabilities are
    /// `softmax(logits / T)`; None reads as 1 (the model's own, uncalibrated).
    pub temperature: Option<f32>,
    /// The out-of-domain guard's statistics (`safeuav calibrate`); None: the guard is off.
    pub guard: Option<crate::guard::Guard>,
    /// Every other key (provenance: source file, its sha256, converter version, ...).
    pub extra: BTreeMap<String, String>,
}

pub(crate) const KEYS: [&str; 10] = [
    "safeuav.format_version",
    "safeuav.arch",
    "safeuav.in_channels",
    "safeuav.out_channels",
    "safeuav.task",
    "safeuav.inputs",
    "safeuav.color_order",
    "safeuav.normalize",
    "safeuav.depth_scale",
    "safeuav.temperature",
];

/// The keys of a metadata map that are not the engine's own (provenance and the like).
pub(crate) fn extra_keys(map: &BTreeMap<String, String>) -> BTreeMap<String, String> {
    map.iter()
        // Every guard key, the outlier head's too: a recalibration without a head must not carry an
        // old head's keys over as provenance (they would be read back as the new guard's head).
        .filter(|(k, _)| !KEYS.contains(&k.as_str()) && !k.starts_with("safeuav.guard."))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect()
}

fn bad(key: &str, expected: impl Into<String>, found: impl Into<String>) -> ModelError {
    ModelError::BadMetadata { key: key.into(), expected: expected.into(), found: found.into() }
}

impl ModelMeta {
    /// Defaults for a net and task: RGB (grey below 3 channels) plus one depth map per extra
    /// channel, div255, rgb order.
    pub fn new(arch: Arch, task: Task, in_channels: usize) -> Self {
        let (first, rest) =
            if in_channels >= 3 { (InputMap::Rgb, in_channels - 3) } else { (InputMap::Gray, in_channels.saturating_sub(1)) };
        let mut inputs = vec![first];
        inputs.extend(std::iter::repeat_n(InputMap::Depth, rest));
        ModelMeta {
            arch,
            in_channels,
            out_channels: task.out_channels(),
            task,
            inputs,
            color_order: ColorOrder::Rgb,
            normalize: Normalize::Div255,
            depth_scale: (task == Task::Depth).then_some(323.485),
            temperature: None,
            guard: None,
            extra: BTreeMap::new(),
        }
    }

    /// Whether the net reads one grey channel where a colour net reads RGB (its first input map).
    pub fn gray_input(&self) -> bool {
        self.inputs.first() == Some(&InputMap::Gray)
    }

    /// Parses and cross-checks the metadata map.
    pub fn from_map(map: &BTreeMap<String, String>) -> Result<Self, ModelError> {
        let get = |key: &'static str, expected: &'static str| {
            map.get(key).map(String::as_str).ok_or(ModelError::MissingMetadata { key, expected })
        };
        let int = |key: &'static str| -> Result<usize, ModelError> {
            let v = get(key, "an integer")?;
            v.parse().map_err(|_| bad(key, "an integer", v))
        };
        let version = get("safeuav.format_version", "the format version, 1")?;
        if version != FORMAT_VERSION.to_string() {
            return Err(bad("safeuav.format_version", FORMAT_VERSION.to_string(), version));
        }
        let arch = get("safeuav.arch", "large or small")?;
        let arch = arch.parse::<Arch>().map_err(|_| bad("safeuav.arch", "large or small", arch))?;
        let in_channels = int("safeuav.in_channels")?;
        let out_channels = int("safeuav.out_channels")?;
        fn parsed<T: FromStr>(v: &str, key: &'static str, expected: &'static str) -> Result<T, ModelError> {
            v.parse().map_err(|_| bad(key, expected, v))
        }
        let task: Task = parsed(get("safeuav.task", "depth, hvo or hazard")?, "safeuav.task", "depth, hvo or hazard")?;
        let inputs = InputMap::parse_list(get("safeuav.inputs", "comma-separated maps, e.g. rgb or rgb,depth")?)?;
        let color_order: ColorOrder = parsed(get("safeuav.color_order", "rgb or bgr")?, "safeuav.color_order", "rgb or bgr")?;
        let normalize: Normalize =
            parsed(get("safeuav.normalize", "div255 or minmax-frame")?, "safeuav.normalize", "div255 or minmax-frame")?;
        let depth_scale = match map.get("safeuav.depth_scale") {
            None => None,
            Some(v) => match v.parse::<f32>() {
                Ok(x) if x.is_finite() && x > 0.0 => Some(x),
                _ => return Err(bad("safeuav.depth_scale", "a positive number of metres per output unit", v)),
            },
        };
        let temperature = match map.get("safeuav.temperature") {
            None => None,
            Some(v) => match v.parse::<f32>() {
                Ok(t) if t.is_finite() && (MIN_TEMPERATURE..=MAX_TEMPERATURE).contains(&t) => Some(t),
                _ => return Err(bad("safeuav.temperature", format!("a softmax temperature in [{MIN_TEMPERATURE}, {MAX_TEMPERATURE}]"), v)),
            },
        };
        let guard = crate::guard::Guard::from_map(map, arch)?;
        let extra = extra_keys(map);
        let meta =
            ModelMeta { arch, in_channels, out_channels, task, inputs, color_order, normalize, depth_scale, temperature, guard, extra };
        meta.check()?;
        Ok(meta)
    }

    /// The fields agree with one another (channels with inputs and task, depth scale with task).
    pub fn check(&self) -> Result<(), ModelError> {
        let from_inputs: usize = self.inputs.iter().map(|m| m.channels()).sum();
        if from_inputs != self.in_channels {
            return Err(bad(
                "safeuav.inputs",
                format!("maps totalling safeuav.in_channels = {} channels", self.in_channels),
                format!("{} ({from_inputs} channels)", self.inputs_string()),
            ));
        }
        if self.out_channels != self.task.out_channels() {
            return Err(bad(
                "safeuav.out_channels",
                format!("{} for task {}", self.task.out_channels(), self.task.name()),
                self.out_channels.to_string(),
            ));
        }
        match (self.task, self.depth_scale) {
            (Task::Depth, None) => Err(ModelError::MissingMetadata {
                key: "safeuav.depth_scale",
                expected: "metres per output unit, required for depth models",
            }),
            (Task::Hvo | Task::Hazard, Some(s)) => {
                Err(bad("safeuav.depth_scale", format!("absent for a {} model", self.task.name()), s.to_string()))
            }
            (Task::Depth, _) if self.temperature.is_some() => Err(bad("safeuav.temperature", "absent for a depth model", "a temperature")),
            _ => Ok(()),
        }
    }

    /// `safeuav.inputs` as written in the file.
    pub fn inputs_string(&self) -> String {
        self.inputs.iter().map(|m| m.name()).collect::<Vec<_>>().join(",")
    }

    /// The metadata map to write.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = self.extra.clone();
        let mut put = |k: &str, v: String| m.insert(k.to_string(), v);
        put("safeuav.format_version", FORMAT_VERSION.to_string());
        put("safeuav.arch", self.arch.name().into());
        put("safeuav.in_channels", self.in_channels.to_string());
        put("safeuav.out_channels", self.out_channels.to_string());
        put("safeuav.task", self.task.name().into());
        put("safeuav.inputs", self.inputs_string());
        put("safeuav.color_order", self.color_order.to_string());
        put("safeuav.normalize", self.normalize.to_string());
        if let Some(s) = self.depth_scale {
            put("safeuav.depth_scale", s.to_string());
        }
        if let Some(t) = self.temperature {
            put("safeuav.temperature", t.to_string());
        }
        if let Some(g) = &self.guard {
            g.to_map(&mut m);
        }
        m
    }
}

impl fmt::Display for ColorOrder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ColorOrder::Rgb => "rgb",
            ColorOrder::Bgr => "bgr",
        })
    }
}

impl fmt::Display for Normalize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Normalize::Div255 => "div255",
            Normalize::MinMaxFrame => "minmax-frame",
        })
    }
}
