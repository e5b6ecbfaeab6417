//! What each kernel family declares, in one table: its source, its override constants and its
//! storage bindings. The WGSL declarations are written from it ([`Contract::instantiate`]); the
//! host builds a pipeline's constants and bind group layout through it (a constant the kernel does
//! not declare, or one it declares and is not given, is an error at engine build, not a validation
//! failure on a device). Device-free tests reflect every instantiated module with naga against the
//! table (the conv families' every variant in `conv_build.rs`'s naga test), and pin the table
//! itself to the declarations the kernels were written against (`declarations_are_pinned`).

// In the CPU-only build only the tuning cache's key reads the tables.
#![cfg_attr(not(feature = "gpu"), allow(dead_code))]

use super::sources;

/// An override constant's WGSL type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ty {
    U32,
    I32,
    F32,
    Bool,
}

impl Ty {
    fn wgsl(self) -> &'static str {
        match self {
            Ty::U32 => "u32",
            Ty::I32 => "i32",
            Ty::F32 => "f32",
            Ty::Bool => "bool",
        }
    }
}

/// An override constant the host gives a value.
pub struct Override {
    pub name: &'static str,
    pub ty: Ty,
    /// Its WGSL initialiser, if any (the module's value until a pipeline is built; the host
    /// still gives every override a value, [`Contract::constants`]).
    pub default: Option<&'static str>,
    /// What it is (emitted as the declaration's comment).
    pub doc: &'static str,
}

/// Shorthands for the tables below.
const fn u(name: &'static str, doc: &'static str) -> Override {
    Override { name, ty: Ty::U32, default: None, doc }
}
const fn flag(name: &'static str, doc: &'static str) -> Override {
    Override { name, ty: Ty::Bool, default: None, doc }
}

/// A storage binding's access.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
    /// The conv source: read, or read_write when a layer reads and writes one tensor (the host
    /// gives `SRC_ACCESS`; [`Contract::read_only`] with `src_rw`).
    Src,
}

/// A storage binding's element type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Elem {
    /// A fixed WGSL type.
    Fixed(&'static str),
    /// The type the host gives as this template parameter (`SRC_T`: f32, f16 or a vec4 of one).
    Param(&'static str),
    /// A vec4 of that parameter.
    Vec4(&'static str),
    /// A vec4 of the parameter when the flag the host gives is 1, else the parameter (the conv
    /// epilogue's `*_VEC4`: every pixel's channels of the slice start on a vec4 and come in whole
    /// vec4s, so it moves four channels an access).
    Vec4If(&'static str, &'static str),
    /// `atomic<u32>`: a fixed count, or runtime-sized.
    Atomics(Option<u32>),
}

/// A storage binding in group 0 (its index is its place in [`Contract::bindings`]).
pub struct Binding {
    pub name: &'static str,
    pub access: Access,
    pub elem: Elem,
    pub doc: &'static str,
}

const fn bind(name: &'static str, access: Access, elem: Elem, doc: &'static str) -> Binding {
    Binding { name, access, elem, doc }
}

/// A kernel's interface: what the host gives it and what its WGSL declares, from one table.
/// [`Contract::instantiate`] writes the declarations into the template's `{{DECLARATIONS}}`.
pub struct Contract {
    /// What the kernel is, for messages.
    pub name: &'static str,
    /// Its WGSL template.
    pub source: &'static str,
    /// The override constants the host gives a value, each of them (the module may derive more
    /// from these, with initialisers).
    pub overrides: &'static [Override],
    /// Its storage bindings in group 0, by binding index.
    pub bindings: &'static [Binding],
}

use Access::{Read, ReadWrite};

/// The conv families (`kernels/conv_common.wgsl` with `conv.wgsl`, `conv_tiled.wgsl` or
/// `conv_matrix.wgsl`, as `conv_build.rs` instantiates them).
pub const CONV: Contract = Contract {
    name: "conv",
    source: sources::CONV_COMMON,
    overrides: &[
        u("MODE", "0 = conv, 1 = transposed conv (stride 2, main_phase only)"),
        u("KSIZE", "3, or 1 for the head"),
        u("STRIDE", ""),
        u("DILATION", ""),
        Override { name: "PAD", ty: Ty::I32, default: None, doc: "" },
        u("IN_H", ""),
        u("IN_W", ""),
        u("IN_STRIDE", "channels per pixel of the source tensor"),
        u("IN_OFFSET", "first channel of the source slice"),
        u("CIN", ""),
        u("GRID_H", "rows of the dispatch grid (output rows, or q rows for MODE 1)"),
        u("GRID_W", ""),
        u("OUT_H", ""),
        u("OUT_W", ""),
        u("OUT_STRIDE", ""),
        u("OUT_OFFSET", ""),
        u("COUT", ""),
        u("COUT_PAD", "COUT rounded up to 4*COV"),
        u("IMAGES", ""),
        u("ROW_INVOCATIONS", "invocations per dispatch row (the grid is 2D past 65535 workgroups)"),
        flag("RELU", ""),
        u("VALID_H", "outside [0, VALID_H) x [0, VALID_W) the conv value is 0"),
        u("VALID_W", ""),
        flag("HAS_SKIP", "add skip[pixel, SKIP_OFFSET + co] after the ReLU"),
        u("SKIP_STRIDE", ""),
        u("SKIP_OFFSET", ""),
        u("SUM_MODE", "0 none, 1 sum = value, 2 sum += value"),
        u("SUM_STRIDE", ""),
        u("SUM_OFFSET", ""),
        u("LAYER", "plan index, reported when this layer computes a non-finite value"),
    ],
    bindings: &[
        bind("src", Access::Src, Elem::Param("SRC_T"), ""),
        bind("weights", Read, Elem::Vec4("W_T"), ""),
        bind("bias", Read, Elem::Fixed("vec4<f32>"), ""),
        bind("dst", ReadWrite, Elem::Vec4If("DST_T", "DST_VEC4"), ""),
        bind("skip", Read, Elem::Vec4If("SKIP_T", "SKIP_VEC4"), ""),
        bind("sum", ReadWrite, Elem::Vec4If("SUM_T", "SUM_VEC4"), ""),
        bind(
            "faults",
            ReadWrite,
            Elem::Atomics(Some(4)),
            "the run's numerical faults, cleared before it and read back with the output: [0] stores that met a NaN, an infinity or a value beyond DST_T's range; [1] 65535 - the first such layer",
        ),
    ],
};

/// 2x2 max pool (`kernels/maxpool.wgsl`).
pub const MAXPOOL: Contract = Contract {
    name: "maxpool",
    source: sources::MAXPOOL,
    overrides: &[
        u("IN_H", ""),
        u("IN_W", ""),
        u("IN_STRIDE", ""),
        u("IN_OFFSET", ""),
        u("CHANNELS", ""),
        u("OUT_STRIDE", ""),
        u("OUT_OFFSET", ""),
        u("TOTAL", "images * out pixels * channels"),
        u("ROW_INVOCATIONS", "invocations per dispatch row (the grid is 2D past 65535 workgroups)"),
    ],
    bindings: &[bind("src", Read, Elem::Param("SRC_T"), ""), bind("dst", ReadWrite, Elem::Param("DST_T"), "")],
};

/// RGB8 normalisation (`kernels/frame.wgsl`).
pub const FRAME: Contract = Contract {
    name: "frame",
    source: sources::FRAME,
    overrides: &[
        u("WIDTH", ""),
        u("HEIGHT", ""),
        u("CHANNELS", "input channels of the net (RGB goes to 0..3, grey to 0)"),
        u("PIXELS", "images * height * width"),
        flag("BGR", ""),
        flag("MINMAX", "per-frame (x - min) / (max - min), else x / 255"),
        flag("GRAY", "one grey channel: BT.601 luma of the normalised colours"),
        u("ROW_INVOCATIONS", ""),
    ],
    bindings: &[
        bind("rgb", Read, Elem::Fixed("u32"), "packed bytes, 4 per u32"),
        bind("ranges", ReadWrite, Elem::Atomics(None), "per frame: [255 - min, max]"),
        bind("net_input", ReadWrite, Elem::Fixed("f32"), ""),
    ],
};

/// Softmax and argmax of the head (`kernels/head.wgsl`).
pub const HEAD: Contract = Contract {
    name: "head",
    source: sources::HEAD,
    overrides: &[
        u("PIXELS", "images * height * width"),
        u("CLASSES", ""),
        u("ROW_INVOCATIONS", ""),
        Override { name: "INV_TEMPERATURE", ty: Ty::F32, default: Some("1.0"), doc: "1 / the model's softmax temperature (calibration)" },
    ],
    bindings: &[
        bind("logits", ReadWrite, Elem::Fixed("f32"), ""),
        bind("classes", ReadWrite, Elem::Fixed("u32"), "4 class indices per u32"),
        bind(
            "faults",
            ReadWrite,
            Elem::Atomics(Some(4)),
            "the run's numerical faults (see CONV); [2] counts pixels whose logits were not all finite",
        ),
    ],
};

/// The guard's per-group sums (`kernels/guard.wgsl`).
pub const GUARD: Contract = Contract {
    name: "guard",
    source: sources::GUARD,
    overrides: &[
        u("PIXELS", "pixels of one image"),
        u("CHANNELS", "channels of the tensor"),
        u("PER_GROUP", "neighbouring channels pooled together"),
        u("GROUPS", "CHANNELS / PER_GROUP"),
        u("OUT_OFFSET", "this tap's first value in the image's slice of `pooled`"),
    ],
    bindings: &[
        bind("src", Read, Elem::Param("SRC_T"), "one image, [PIXELS, CHANNELS]"),
        bind("pooled", ReadWrite, Elem::Fixed("f32"), "one image's slice"),
    ],
};

/// The two-stage copy of the first net's output into the second's input (`kernels/channels.wgsl`).
pub const CHANNELS: Contract = Contract {
    name: "channels",
    source: sources::CHANNELS,
    overrides: &[
        u("ITEMS", "pixels * SRC_CHANNELS"),
        u("SRC_CHANNELS", ""),
        u("DST_CHANNELS", ""),
        u("DST_OFFSET", ""),
        u("ROW_INVOCATIONS", ""),
    ],
    bindings: &[bind("src", Read, Elem::Fixed("f32"), ""), bind("dst", ReadWrite, Elem::Fixed("f32"), "")],
};

impl Contract {
    /// Whether each binding is read-only, for the bind group layout (`src_rw`: a conv layer
    /// whose source is also its destination).
    pub fn read_only(&self, src_rw: bool) -> Vec<bool> {
        self.bindings
            .iter()
            .map(|b| match b.access {
                Read => true,
                ReadWrite => false,
                Access::Src => !src_rw,
            })
            .collect()
    }

    /// The WGSL declarations of the overrides and bindings: types given as template parameters
    /// stay `{{NAME}}` placeholders for [`super::kernels::instantiate`]; a `Vec4If` flag is read
    /// from `subs` (an error if it is not there).
    pub fn declarations(&self, subs: &[(&str, String)]) -> crate::Result<String> {
        let mut out = String::new();
        let comment = |doc: &str| if doc.is_empty() { String::new() } else { format!(" // {doc}") };
        for o in self.overrides {
            let init = o.default.map_or(String::new(), |d| format!(" = {d}"));
            out += &format!("override {}: {}{init};{}\n", o.name, o.ty.wgsl(), comment(o.doc));
        }
        for (i, b) in self.bindings.iter().enumerate() {
            let access = match b.access {
                Read => "read",
                ReadWrite => "read_write",
                Access::Src => "{{SRC_ACCESS}}",
            };
            let param = |p: &str| format!("{{{{{p}}}}}");
            let elem = match b.elem {
                Elem::Fixed(t) => t.to_string(),
                Elem::Param(p) => param(p),
                Elem::Vec4(p) => format!("vec4<{}>", param(p)),
                Elem::Vec4If(p, f) => match subs.iter().find(|(k, _)| *k == f).map(|(_, v)| v.as_str()) {
                    Some("1") => format!("vec4<{}>", param(p)),
                    Some("0") => param(p),
                    other => {
                        return Err(crate::Error::Gpu(format!(
                            "kernel {}: binding {} needs the flag {f} as 0 or 1, found {other:?}",
                            self.name, b.name
                        )))
                    }
                },
                Elem::Atomics(Some(n)) => format!("atomic<u32>, {n}"),
                Elem::Atomics(None) => "atomic<u32>".into(),
            };
            out += &format!("@group(0) @binding({i}) var<storage, {access}> {}: array<{elem}>;{}\n", b.name, comment(b.doc));
        }
        Ok(out)
    }

    /// `template` (this kernel's source, or it after another's, as the conv families join
    /// `conv_common.wgsl` to theirs) with its `{{DECLARATIONS}}` written from the contract, then
    /// instantiated with `subs` ([`super::kernels::instantiate`]: every error there).
    #[cfg(feature = "gpu")]
    pub fn instantiate(&self, template: &str, subs: &[(&str, String)]) -> crate::Result<String> {
        if template.matches("{{DECLARATIONS}}").count() != 1 {
            return Err(crate::Error::Gpu(format!("kernel {}: expected one {{{{DECLARATIONS}}}} in its template", self.name)));
        }
        let text = template.replace("{{DECLARATIONS}}", &self.declarations(subs)?);
        super::kernels::instantiate(&text, subs)
    }

    /// `constants` if they are exactly the kernel's overrides (each once), else an error naming
    /// the first that is not declared, given twice, or missing.
    pub fn constants<'a>(&self, constants: &'a [(&'a str, f64)]) -> crate::Result<&'a [(&'a str, f64)]> {
        let bad = |what: String| crate::Error::Gpu(format!("kernel {}: {what}", self.name));
        let names: Vec<&str> = self.overrides.iter().map(|o| o.name).collect();
        for (i, (k, _)) in constants.iter().enumerate() {
            if !names.contains(k) {
                return Err(bad(format!("the constant {k} is not one of its overrides {names:?}")));
            }
            if constants[..i].iter().any(|(j, _)| j == k) {
                return Err(bad(format!("the constant {k} is given twice")));
            }
        }
        if let Some(missing) = names.iter().find(|o| !constants.iter().any(|(k, _)| k == *o)) {
            return Err(bad(format!("its override {missing} is given no value")));
        }
        Ok(constants)
    }
}

/// Checks `module` (an instantiated kernel) against `c`: every override without an initialiser is
/// one the contract gives, of its type, and every one it gives is declared; each storage binding
/// in group 0 at the index, name and access the contract says (`read_only`). Panics naming the
/// difference (tests only).
#[cfg(all(test, feature = "gpu"))]
pub(super) fn check_module(c: &Contract, read_only: &[bool], module: &naga::Module, label: &str) {
    for (_, o) in module.overrides.iter() {
        let name = o.name.clone().expect("named override");
        let given = c.overrides.iter().find(|g| g.name == name);
        assert!(o.init.is_some() || given.is_some(), "{label}: override {name} has no initialiser and the contract gives it no value");
        if let Some(g) = given {
            let want = match g.ty {
                Ty::U32 => naga::Scalar::U32,
                Ty::I32 => naga::Scalar::I32,
                Ty::F32 => naga::Scalar::F32,
                Ty::Bool => naga::Scalar::BOOL,
            };
            assert_eq!(module.types[o.ty].inner, naga::TypeInner::Scalar(want), "{label}: override {name}'s type");
        }
    }
    for o in c.overrides {
        assert!(
            module.overrides.iter().any(|(_, m)| m.name.as_deref() == Some(o.name)),
            "{label}: the contract gives {}, which the module does not declare",
            o.name
        );
    }
    let mut bindings: Vec<(u32, String, bool)> = module
        .global_variables
        .iter()
        .filter_map(|(_, g)| {
            let b = g.binding.as_ref()?;
            assert_eq!(b.group, 0, "{label}: {:?} outside group 0", g.name);
            match g.space {
                naga::AddressSpace::Storage { access } => {
                    Some((b.binding, g.name.clone().unwrap_or_default(), !access.contains(naga::StorageAccess::STORE)))
                }
                other => panic!("{label}: {:?} is not a storage binding: {other:?}", g.name),
            }
        })
        .collect();
    bindings.sort();
    let want: Vec<(u32, String, bool)> =
        c.bindings.iter().zip(read_only).enumerate().map(|(i, (b, &r))| (i as u32, b.name.to_string(), r)).collect();
    assert_eq!(bindings, want, "{label}: the module's bindings (index, name, read-only) against the contract's");
}

#[cfg(all(test, feature = "gpu"))]
mod tests {
    use super::*;

    /// Every non-conv contract against its module as naga reads it ([`check_module`]).
    #[test]
    fn each_kernel_declares_what_its_contract_says() {
        let types = |ty: &str| vec![("SRC_T", ty.to_string()), ("DST_T", ty.to_string())];
        let cases: Vec<(&Contract, Vec<(&str, String)>)> = vec![
            (&MAXPOOL, types("f32")),
            (&MAXPOOL, types("f16")),
            (&FRAME, vec![]),
            (&HEAD, vec![]),
            (&GUARD, vec![("SRC_T", "f32".into())]),
            (&GUARD, vec![("SRC_T", "f16".into())]),
            (&CHANNELS, vec![]),
        ];
        for (c, subs) in cases {
            let source = c.instantiate(c.source, &subs).unwrap();
            let module = naga::front::wgsl::parse_str(&source).unwrap_or_else(|e| panic!("{}: {}", c.name, e.emit_to_string(&source)));
            check_module(c, &c.read_only(false), &module, c.name);
        }
    }

    /// The tables write exactly what the kernels declared by hand before them (pinned in
    /// tests/fixtures/kernel_declarations.txt, from kernels/*.wgsl at 0066e30): a binding moved,
    /// an access or a type changed in a table is a difference here, where naga and the reflection
    /// test, reading the module the table wrote, would agree with it.
    #[test]
    fn declarations_are_pinned() {
        let pinned = include_str!("../../tests/fixtures/kernel_declarations.txt");
        let mut sections = std::collections::BTreeMap::new();
        let mut name = String::new();
        for line in pinned.lines().filter(|l| !l.starts_with('#')) {
            match line.strip_prefix("== ") {
                Some(n) => name = n.to_string(),
                None => sections.entry(name.clone()).or_insert_with(Vec::new).push(line.to_string()),
            }
        }
        let strip = |text: String| -> Vec<String> { text.lines().map(|l| l.split(" //").next().unwrap().trim_end().to_string()).collect() };
        for c in [&MAXPOOL, &CHANNELS, &FRAME, &HEAD, &GUARD] {
            assert_eq!(strip(c.declarations(&[]).unwrap()), sections[c.name], "{}", c.name);
        }
        for (tag, flags) in [("1 0 1", ["1", "0", "1"]), ("0 1 0", ["0", "1", "0"])] {
            let subs: Vec<(&str, String)> = ["DST_VEC4", "SKIP_VEC4", "SUM_VEC4"].into_iter().zip(flags.map(String::from)).collect();
            assert_eq!(strip(CONV.declarations(&subs).unwrap()), sections[&format!("conv {tag}")], "conv {tag}");
        }
    }

    /// The declarations come from the table: a flag a vec4 binding needs, missing or not 0/1, is
    /// an error; so is a template without exactly one `{{DECLARATIONS}}`.
    #[test]
    fn declarations_are_written_from_the_table() {
        let text = MAXPOOL.declarations(&[]).unwrap();
        assert!(text.contains("override TOTAL: u32; // images * out pixels * channels\n"), "{text}");
        assert!(text.contains("@group(0) @binding(1) var<storage, read_write> dst: array<{{DST_T}}>;"), "{text}");
        assert!(HEAD.declarations(&[]).unwrap().contains("override INV_TEMPERATURE: f32 = 1.0;"));
        let flags = |d: &str| vec![("DST_VEC4", d.to_string()), ("SKIP_VEC4", "0".to_string()), ("SUM_VEC4", "1".to_string())];
        let conv = CONV.declarations(&flags("1")).unwrap();
        assert!(
            conv.contains("var<storage, read_write> dst: array<vec4<{{DST_T}}>>;") && conv.contains("skip: array<{{SKIP_T}}>;"),
            "{conv}"
        );
        assert!(conv.contains("var<storage, {{SRC_ACCESS}}> src"), "{conv}");
        for bad in [flags("2"), flags("1")[1..].to_vec()] {
            let e = CONV.declarations(&bad).unwrap_err().to_string();
            assert!(e.contains("binding dst needs the flag DST_VEC4 as 0 or 1"), "{e}");
        }
        for template in ["fn main() {}", "{{DECLARATIONS}}\n{{DECLARATIONS}}"] {
            let e = CHANNELS.instantiate(template, &[]).unwrap_err().to_string();
            assert!(e.contains("expected one {{DECLARATIONS}}"), "{e}");
        }
    }

    #[test]
    fn constants_must_be_exactly_the_overrides() {
        let all: Vec<(&str, f64)> = CHANNELS.overrides.iter().map(|o| (o.name, 1.0)).collect();
        assert_eq!(CHANNELS.constants(&all).unwrap().len(), 5);
        let e = |c: &[(&str, f64)]| CHANNELS.constants(c).unwrap_err().to_string();
        let mut typo = all.clone();
        typo[0].0 = "ITMES";
        assert!(e(&typo).contains("the constant ITMES is not one of its overrides"), "{}", e(&typo));
        assert!(e(&all[1..]).contains("its override ITEMS is given no value"), "{}", e(&all[1..]));
        let mut twice = all.clone();
        twice.push(("ITEMS", 2.0));
        assert!(e(&twice).contains("the constant ITEMS is given twice"));
    }
}
