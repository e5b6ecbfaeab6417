use super::*;
use crate::net::Arch;

fn small_hvo() -> Model {
    Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 7, DType::F32).unwrap()
}

fn reload_err(bytes: &[u8]) -> ModelError {
    match Model::from_bytes(bytes, "m.safetensors") {
        Err(Error::Model { error, path }) => {
            assert_eq!(path, "m.safetensors");
            error
        }
        other => panic!("expected a model error, got {other:?}"),
    }
}

/// Serialises raw tensors with a metadata map, bypassing [`Model`]'s own checks.
fn raw(tensors: &[(&str, Dtype, Vec<usize>, Vec<u8>)], meta: &BTreeMap<String, String>) -> Vec<u8> {
    let views: Vec<_> = tensors.iter().map(|(n, d, s, b)| (n.to_string(), TensorView::new(*d, s.clone(), b).unwrap())).collect();
    safetensors::serialize(views, Some(meta.clone().into_iter().collect())).unwrap()
}

fn tensors_of(m: &Model) -> Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> {
    m.tensors
        .iter()
        .map(|(n, t)| (n.as_str(), Dtype::F32, t.shape.clone(), t.values.iter().flat_map(|v| v.to_le_bytes()).collect()))
        .collect()
}

#[test]
fn round_trips_in_f32_and_f16() {
    let m = small_hvo();
    let back = Model::from_bytes(&m.to_bytes(DType::F32).unwrap(), "x").unwrap();
    assert_eq!(back.tensors, m.tensors);
    assert_eq!(back.meta, m.meta);
    let half = Model::from_bytes(&m.to_bytes(DType::F16).unwrap(), "x").unwrap();
    let t = half.tensor("down1.weight");
    assert_eq!(t.dtype, DType::F16);
    let max_err = t.values.iter().zip(&m.tensor("down1.weight").values).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(max_err > 0.0 && max_err < 1e-3, "{max_err}");
    assert_eq!(m.param_count(), 1_029_249 + 2 * 17);
}

#[test]
fn missing_extra_and_misshaped_tensors_are_named() {
    let m = small_hvo();
    let meta = m.meta.to_map();
    let mut t = tensors_of(&m);
    t.retain(|x| x.0 != "up2.bias");
    assert_eq!(reload_err(&raw(&t, &meta)), ModelError::MissingTensor { name: "up2.bias".into(), expected: vec![32] });

    let mut t = tensors_of(&m);
    t.push(("up9.weight", Dtype::F32, vec![1], vec![0; 4]));
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::UnexpectedTensor { name, .. } if name == "up9.weight"));

    let mut t = tensors_of(&m);
    let i = t.iter().position(|x| x.0 == "down1.weight").unwrap();
    t[i] = ("down1.weight", Dtype::F32, vec![16, 4, 3, 3], vec![0; 16 * 4 * 9 * 4]);
    assert_eq!(
        reload_err(&raw(&t, &meta)),
        ModelError::ShapeMismatch { name: "down1.weight".into(), expected: vec![16, 3, 3, 3], found: vec![16, 4, 3, 3] }
    );
    let msg = Error::Model { path: "m".into(), error: reload_err(&raw(&t, &meta)) }.to_string();
    assert!(msg.contains("down1.weight") && msg.contains("[16, 3, 3, 3]") && msg.contains("[16, 4, 3, 3]"), "{msg}");
}

#[test]
fn wrong_dtype_and_non_finite_values_are_rejected() {
    let m = small_hvo();
    let meta = m.meta.to_map();
    let mut t = tensors_of(&m);
    let i = t.iter().position(|x| x.0 == "down1.bias").unwrap();
    t[i] = ("down1.bias", Dtype::I32, vec![16], vec![0; 64]);
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::UnsupportedDtype { name, found } if name == "down1.bias" && found == "I32"));

    let mut t = tensors_of(&m);
    let i = t.iter().position(|x| x.0 == "up1.bias").unwrap();
    t[i].3[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::NonFinite { name, index: 2, .. } if name == "up1.bias"));
}

#[test]
fn missing_and_inconsistent_metadata_are_rejected() {
    let m = small_hvo();
    let t = tensors_of(&m);
    let mut meta = m.meta.to_map();
    meta.remove("safeuav.arch");
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::MissingMetadata { key: "safeuav.arch", .. }));

    let mut meta = m.meta.to_map();
    meta.insert("safeuav.out_channels".into(), "1".into());
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::BadMetadata { key, .. } if key == "safeuav.out_channels"));

    let mut meta = m.meta.to_map();
    meta.insert("safeuav.inputs".into(), "rgb,depth".into());
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::BadMetadata { key, .. } if key == "safeuav.inputs"));

    let mut meta = m.meta.to_map();
    meta.insert("safeuav.arch".into(), "large".into());
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::MissingTensor { name, .. } if name == "downBlock1.conv1.weight"));

    let mut meta = m.meta.to_map();
    meta.insert("safeuav.format_version".into(), "2".into());
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::BadMetadata { key, .. } if key == "safeuav.format_version"));

    let mut meta = m.meta.to_map();
    meta.insert("safeuav.task".into(), "depth".into());
    assert!(matches!(reload_err(&raw(&t, &meta)), ModelError::BadMetadata { key, .. } if key == "safeuav.out_channels"));

    let depth = Model::seeded(ModelMeta::new(Arch::Small, Task::Depth, 3), 7, DType::F32).unwrap();
    let mut meta = depth.meta.to_map();
    meta.remove("safeuav.depth_scale");
    assert!(matches!(reload_err(&raw(&tensors_of(&depth), &meta)), ModelError::MissingMetadata { key: "safeuav.depth_scale", .. }));
    assert_eq!(
        reload_err(&raw(&tensors_of(&depth), &BTreeMap::new())),
        ModelError::MissingMetadata { key: "safeuav.format_version", expected: "the format version, 1" }
    );
}

#[test]
fn truncated_and_garbage_files_are_format_errors() {
    let bytes = small_hvo().to_bytes(DType::F32).unwrap();
    for cut in [0, 4, 8, 100, bytes.len() / 2, bytes.len() - 1] {
        assert!(matches!(reload_err(&bytes[..cut]), ModelError::Format(_)), "cut at {cut}");
    }
    assert!(matches!(reload_err(b"GIF89a this is not a model at all"), ModelError::Format(_)));
}

#[test]
fn save_is_atomic_and_leaves_no_temporary() {
    let dir = std::env::temp_dir().join(format!("safeuav-save-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.safetensors");
    small_hvo().save(&path, DType::F16).unwrap();
    assert!(Model::load(&path).is_ok());
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
    assert!(small_hvo().save(dir.join("no/such/dir/m.safetensors"), DType::F32).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}
