//! The smallest flight-software loop: load a model, build the engine once, run frames.
//!
//!     cargo run --release --example minimal -- [MODEL.safetensors] [IMAGE]
//!
//! Without a model it uses seeded weights (meaningless output); without an image, a gradient.

use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Engine, EngineConfig, Input, Model, Output};

fn main() -> safeuav::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model = match args.first() {
        Some(path) => Model::load(path)?,
        None => Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 1, DType::F32)?,
    };
    let (h, w) = (240, 320);
    let frame: Vec<u8> = match args.get(1) {
        Some(path) => {
            let img = image::open(path).map_err(|e| safeuav::Error::Image { path: path.into(), message: e.to_string() })?;
            image::imageops::resize(&img.to_rgb8(), w as u32, h as u32, image::imageops::FilterType::Triangle).into_raw()
        }
        None => (0..h * w * 3).map(|i| (i % 251) as u8).collect(),
    };

    let mut engine = Engine::new(&model, &EngineConfig::default())?; // auto: GPU if there is one
    println!("running on {}", engine.device());
    let (oh, ow, channels) = engine.output_shape();
    let mut output = vec![0.0f32; oh * ow * channels];
    let mut classes = vec![0u8; oh * ow];
    for _ in 0..3 {
        // The frame loop: caller-owned buffers, nothing allocated by the engine.
        engine.run_rgb8(&frame, w * 3, &mut output)?;
    }
    if channels == 3 {
        engine.infer(Input::Rgb8 { data: &frame, row_stride: w * 3 }, Output::Classes(&mut classes))?;
        let share = |k: u8| 100.0 * classes.iter().filter(|&&c| c == k).count() as f64 / classes.len() as f64;
        println!("horizontal {:.1}%, vertical {:.1}%, other {:.1}%", share(0), share(1), share(2));
    } else {
        let (lo, hi) = output.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let scale = model.meta.depth_scale.unwrap_or(1.0);
        println!("depth from {:.2} to {:.2} m", lo * scale, hi * scale);
    }
    Ok(())
}
