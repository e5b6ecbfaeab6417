//! What each non-conv kernel declares to the host, in one place: its source, its override
//! constants and its storage bindings. The host builds a pipeline's constants and bind group
//! layout through it (a constant the kernel does not declare, or one it declares and is not given,
//! is an error at engine build, not a validation failure on a device), and a device-free test
//! reflects every instantiated module with naga and compares it with the contract (the conv
//! families' every variant in `conv_build.rs`'s naga test).

use super::sources;

/// A kernel's host-side interface.
pub struct Contract {
    /// What the kernel is, for messages.
    pub name: &'static str,
    /// Its WGSL template.
    pub source: &'static str,
    /// The override constants the host gives a value, each of them (the module may derive more
    /// from these, with initialisers).
    pub overrides: &'static [&'static str],
    /// Its storage bindings in group 0, by binding index: true when read-only.
    pub read_only: &'static [bool],
}

/// The conv families (`kernels/conv_common.wgsl` with `conv.wgsl`, `conv_tiled.wgsl` or
/// `conv_matrix.wgsl`, as `conv_build.rs` instantiates them). Binding 0, the source, is read-write
/// when a layer reads and writes one tensor (`SRC_ACCESS`): [`Contract::conv_bindings`].
pub const CONV: Contract = Contract {
    name: "conv",
    source: sources::CONV_COMMON,
    overrides: &[
        "MODE", "KSIZE", "STRIDE", "DILATION", "PAD", "IN_H", "IN_W", "IN_STRIDE", "IN_OFFSET", "CIN", "GRID_H", "GRID_W", "OUT_H",
        "OUT_W", "OUT_STRIDE", "OUT_OFFSET", "COUT", "COUT_PAD", "IMAGES", "ROW_INVOCATIONS", "RELU", "VALID_H", "VALID_W", "HAS_SKIP",
        "SKIP_STRIDE", "SKIP_OFFSET", "SUM_MODE", "SUM_STRIDE", "SUM_OFFSET", "LAYER",
    ],
    read_only: &[true, true, true, false, true, false, false],
};

/// 2x2 max pool (`kernels/maxpool.wgsl`).
pub const MAXPOOL: Contract = Contract {
    name: "maxpool",
    source: sources::MAXPOOL,
    overrides: &["IN_H", "IN_W", "IN_STRIDE", "IN_OFFSET", "CHANNELS", "OUT_STRIDE", "OUT_OFFSET", "TOTAL", "ROW_INVOCATIONS"],
    read_only: &[true, false],
};

/// RGB8 normalisation (`kernels/frame.wgsl`).
pub const FRAME: Contract = Contract {
    name: "frame",
    source: sources::FRAME,
    overrides: &["WIDTH", "HEIGHT", "CHANNELS", "PIXELS", "BGR", "MINMAX", "GRAY", "ROW_INVOCATIONS"],
    read_only: &[true, false, false],
};

/// Softmax and argmax of the head (`kernels/head.wgsl`).
pub const HEAD: Contract = Contract {
    name: "head",
    source: sources::HEAD,
    overrides: &["PIXELS", "CLASSES", "ROW_INVOCATIONS", "INV_TEMPERATURE"],
    read_only: &[false, false, false],
};

/// The guard's per-group sums (`kernels/guard.wgsl`).
pub const GUARD: Contract = Contract {
    name: "guard",
    source: sources::GUARD,
    overrides: &["PIXELS", "CHANNELS", "PER_GROUP", "GROUPS", "OUT_OFFSET"],
    read_only: &[true, false],
};

/// The two-stage copy of the first net's output into the second's input (`kernels/channels.wgsl`).
pub const CHANNELS: Contract = Contract {
    name: "channels",
    source: sources::CHANNELS,
    overrides: &["ITEMS", "SRC_CHANNELS", "DST_CHANNELS", "DST_OFFSET", "ROW_INVOCATIONS"],
    read_only: &[true, false],
};

impl Contract {
    /// [`CONV`]'s bindings for a layer whose source is (`src_rw`) or is not also its destination.
    pub fn conv_bindings(src_rw: bool) -> [bool; 7] {
        let mut b = [false; 7];
        b.copy_from_slice(CONV.read_only);
        b[0] = !src_rw;
        b
    }

    /// `constants` if they are exactly the kernel's overrides (each once), else an error naming
    /// the first that is not declared, given twice, or missing.
    pub fn constants<'a>(&self, constants: &'a [(&'a str, f64)]) -> crate::Result<&'a [(&'a str, f64)]> {
        let bad = |what: String| crate::Error::Gpu(format!("kernel {}: {what}", self.name));
        for (i, (k, _)) in constants.iter().enumerate() {
            if !self.overrides.contains(k) {
                return Err(bad(format!("the constant {k} is not one of its overrides {:?}", self.overrides)));
            }
            if constants[..i].iter().any(|(j, _)| j == k) {
                return Err(bad(format!("the constant {k} is given twice")));
            }
        }
        if let Some(missing) = self.overrides.iter().find(|o| !constants.iter().any(|(k, _)| k == *o)) {
            return Err(bad(format!("its override {missing} is given no value")));
        }
        Ok(constants)
    }
}

/// Checks `module` (an instantiated kernel) against `c`: every override without an initialiser is
/// one the contract gives, and every one it gives is declared; each storage binding in group 0 at
/// the index and access `read_only` says. Panics naming the difference (tests only).
#[cfg(test)]
pub(super) fn check_module(c: &Contract, read_only: &[bool], module: &naga::Module, label: &str) {
    let declared: Vec<(String, bool)> =
        module.overrides.iter().map(|(_, o)| (o.name.clone().expect("named override"), o.init.is_some())).collect();
    for (name, derived) in &declared {
        assert!(*derived || c.overrides.contains(&name.as_str()), "{label}: override {name} has no initialiser and the contract gives it no value");
    }
    for o in c.overrides {
        assert!(declared.iter().any(|(n, _)| n == o), "{label}: the contract gives {o}, which the module does not declare");
    }
    let mut bindings: Vec<(u32, bool)> = module
        .global_variables
        .iter()
        .filter_map(|(_, g)| {
            let b = g.binding.as_ref()?;
            assert_eq!(b.group, 0, "{label}: {:?} outside group 0", g.name);
            match g.space {
                naga::AddressSpace::Storage { access } => Some((b.binding, !access.contains(naga::StorageAccess::STORE))),
                other => panic!("{label}: {:?} is not a storage binding: {other:?}", g.name),
            }
        })
        .collect();
    bindings.sort();
    let want: Vec<(u32, bool)> = read_only.iter().enumerate().map(|(i, &r)| (i as u32, r)).collect();
    assert_eq!(bindings, want, "{label}: the module's bindings (index, read-only) against the contract's");
}

#[cfg(test)]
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
            let source = super::super::kernels::instantiate(c.source, &subs).unwrap();
            let module = naga::front::wgsl::parse_str(&source).unwrap_or_else(|e| panic!("{}: {}", c.name, e.emit_to_string(&source)));
            check_module(c, c.read_only, &module, c.name);
        }
    }

    #[test]
    fn constants_must_be_exactly_the_overrides() {
        let all: Vec<(&str, f64)> = CHANNELS.overrides.iter().map(|&o| (o, 1.0)).collect();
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
