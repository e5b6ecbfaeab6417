//! `safeuav eval`'s metrics against an independent numpy computation (tests/fixtures/make_eval.py),
//! and the command end to end on a small synthetic dataset.

use safeuav::eval::{Confusion, DepthSums};

#[test]
fn metrics_match_numpy() {
    let path = format!("{}/tests/fixtures/eval_metrics.json", env!("CARGO_MANIFEST_DIR"));
    let cases: Vec<serde_json::Value> = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    assert_eq!(cases.len(), 3);
    for case in cases {
        let ints = |k: &str| case[k].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u8).collect::<Vec<u8>>();
        let floats = |k: &str| case[k].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect::<Vec<f32>>();
        let num = |k: &str| case[k].as_f64().unwrap();
        let mut c = Confusion::default();
        c.add(&ints("truth"), &ints("predicted")).unwrap();
        let m = c.metrics();
        let close = |a: f64, b: f64, what: &str| assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{what}: ours {a}, numpy {b}");
        close(m.accuracy, num("accuracy"), "accuracy");
        close(m.precision, num("precision"), "precision");
        close(m.recall, num("recall"), "recall");
        close(m.miou, num("miou"), "miou");
        close(m.pixel_accuracy, num("pixel_accuracy"), "pixel accuracy");
        for k in 0..3 {
            close(m.iou[k], case["iou"][k].as_f64().unwrap(), "iou");
        }
        let mut d = DepthSums::default();
        let f = num("factor");
        d.add(&floats("depth_predicted"), &floats("depth_truth"), f).unwrap();
        let dm = d.metrics(f, 0.0);
        close(dm.rmse_normalised, num("rmse_normalised"), "rmse");
        close(dm.meters, num("meters"), "meters");
        close(dm.abs_rel, num("abs_rel"), "abs_rel");
        close(dm.delta_1_25, num("delta_1_25"), "delta");
    }
}

/// The command on frames whose labels are the model's own predictions scores 1.0, and a damaged
/// dataset is an error naming the file.
#[test]
fn eval_end_to_end() {
    use safeuav::model::{DType, ModelMeta, Task};
    use safeuav::{Arch, Backend, EngineConfig, Model};
    let dir = std::env::temp_dir().join(format!("safeuav-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    safeuav::synth::write_dataset(&dir, 4, safeuav::synth::Split::Test, 2, (32, 48), &|| ()).unwrap();
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 5, DType::F32).unwrap();
    let config = EngineConfig { backend: Backend::Cpu, ..Default::default() };
    // Overwrite the labels with what the model predicts: every metric must then be perfect.
    let mut engine = safeuav::Engine::new(&model, &EngineConfig { height: 32, width: 48, ..config.clone() }).unwrap();
    for name in ["test_000000", "test_000001"] {
        let rgb = image::open(dir.join("rgb").join(format!("{name}.png"))).unwrap().into_rgb8().into_raw();
        let mut classes = vec![0u8; 32 * 48];
        engine.infer(safeuav::Input::Rgb8 { data: &rgb, row_stride: 48 * 3 }, safeuav::Output::Classes(&mut classes)).unwrap();
        image::GrayImage::from_raw(48, 32, classes).unwrap().save(dir.join("hvo").join(format!("{name}.png"))).unwrap();
    }
    let r = safeuav::eval::evaluate(&model, None, &dir, &config, &Default::default(), &|| ()).unwrap();
    let m = r.hvo.unwrap();
    assert_eq!((r.frames, m.pixel_accuracy), (2, 1.0));
    assert!((m.accuracy - 1.0).abs() < 1e-12 && m.confusion.iter().enumerate().all(|(t, row)| (0..4).all(|p| p == t || row[p] == 0)));
    std::fs::write(dir.join("hvo").join("test_000001.png"), b"not a png").unwrap();
    let e = safeuav::eval::evaluate(&model, None, &dir, &config, &Default::default(), &|| ()).unwrap_err().to_string();
    assert!(e.contains("test_000001.png"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// With world v2's semantic labels an HVO model's probabilities are also judged against the
/// target it is trained for (a hazard's pixels never H): the same as against the labels when no
/// pixel is a hazard, and against labels with every H turned O when every pixel is vegetation,
/// which is also the truth `calibrate` fits the temperature on.
#[test]
fn reliability_against_the_trained_target() {
    use safeuav::eval::reliability::Reliability;
    use safeuav::model::{DType, ModelMeta, Task};
    use safeuav::synth::semantic::{GROUND, VEGETATION};
    use safeuav::{Arch, Backend, EngineConfig, Model};
    let dir = std::env::temp_dir().join(format!("safeuav-eval-target-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (h, w) = (32, 48);
    let spec = safeuav::synth::SetSpec {
        generator: safeuav::synth::Generator::V2,
        seed: 2,
        split: safeuav::synth::Split::Test,
        count: 2,
        height: h,
        width: w,
    };
    safeuav::synth::write_set(&dir, &spec, None, &|| ()).unwrap();
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 5, DType::F32).unwrap();
    let config = EngineConfig { backend: Backend::Cpu, ..Default::default() };
    let names = ["test_000000", "test_000001"];
    let fill = |code: u8| {
        for name in names {
            image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([code]))
                .save(dir.join("semantic").join(format!("{name}.png")))
                .unwrap();
        }
    };
    fill(GROUND);
    let r = safeuav::eval::evaluate(&model, None, &dir, &config, &Default::default(), &|| ()).unwrap();
    let (plain, target) = (r.reliability.unwrap(), r.reliability_hazards_not_h.unwrap());
    assert_eq!(plain.ece, target.ece);
    assert_eq!(plain.bins, target.bins);

    fill(VEGETATION);
    let r = safeuav::eval::evaluate(&model, None, &dir, &config, &Default::default(), &|| ()).unwrap();
    // Independently: the engine's probabilities against the labels with H (0) read as O (2).
    let mut engine = safeuav::Engine::new(&model, &EngineConfig { height: h, width: w, softmax: true, ..config.clone() }).unwrap();
    let mut want = Reliability::default();
    let mut any_h = false;
    for name in names {
        let rgb = image::open(dir.join("rgb").join(format!("{name}.png"))).unwrap().into_rgb8().into_raw();
        let mut p = vec![0f32; h * w * 3];
        engine.infer(safeuav::Input::Rgb8 { data: &rgb, row_stride: w * 3 }, safeuav::Output::F32(&mut p)).unwrap();
        let labels = image::open(dir.join("hvo").join(format!("{name}.png"))).unwrap().into_luma8().into_raw();
        let truth = safeuav::calibrate::truth_of(Task::Hvo, &dir, name, (h, w), true).unwrap();
        for ((probs, &l), &t) in p.chunks_exact(3).zip(&labels).zip(&truth) {
            let expected = if l == 0 { 2 } else { l };
            assert_eq!(t, expected, "calibrate's truth of an H pixel of vegetation is O");
            any_h |= l == 0;
            if l < 3 {
                want.add(probs, expected);
            }
        }
        assert_eq!(safeuav::calibrate::truth_of(Task::Hvo, &dir, name, (h, w), false).unwrap(), labels);
    }
    assert!(any_h, "the frames hold H pixels to turn");
    let target = r.reliability_hazards_not_h.unwrap();
    assert!((target.ece - want.ece()).abs() < 1e-12, "eval {} against {}", target.ece, want.ece());
    assert!((target.ece - r.reliability.unwrap().ece).abs() > 1e-3);
    std::fs::remove_dir_all(&dir).unwrap();
}
