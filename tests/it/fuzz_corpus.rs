//! Every committed fuzz input (fuzz/seeds, fuzz/corpus: the minimised corpus of the long runs, and
//! fuzz/regressions: inputs that once crashed) replayed through the fuzz targets' own bodies, on
//! the stable toolchain: a regression of anything the fuzzers found shows here in CI.

#[path = "../../fuzz/bodies.rs"]
mod bodies;

use std::path::Path;

fn replay(target: &str, body: fn(&[u8])) -> usize {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut count = 0;
    for dir in ["seeds", "corpus", "regressions"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir).join(target)) else { continue };
        let mut files: Vec<_> = entries.flatten().map(|e| e.path()).filter(|p| p.is_file()).collect();
        files.sort();
        for f in files {
            let data = std::fs::read(&f).unwrap();
            let caught = std::panic::catch_unwind(|| body(&data));
            assert!(caught.is_ok(), "{} fails its fuzz target", f.display());
            count += 1;
        }
    }
    count
}

/// One test, so that the C ABI body's shared engine is only ever used from one thread.
#[test]
fn every_committed_fuzz_input_passes_its_target() {
    for (target, body) in [
        ("model_loader", bodies::model_loader as fn(&[u8])),
        ("checkpoint", bodies::checkpoint),
        ("image", bodies::image),
        ("capi", bodies::capi),
        ("landing", bodies::landing),
    ] {
        let n = replay(target, body);
        eprintln!("{target}: {n} inputs");
        assert!(n >= 5, "{target}: only {n} committed inputs");
    }
}
