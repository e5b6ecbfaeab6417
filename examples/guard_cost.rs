//! What the out-of-domain guard costs per frame: the same model at 240x320 with and without the
//! guard's pooling and judgement, runs alternating (so both see the same machine), medians.
//!
//!     cargo run --release --example guard_cost -- [MODEL] [cpu|gpu|reference] [RUNS]

use safeuav::{Backend, Engine, EngineConfig, Model};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map_or("weights/small-hvo.safetensors", String::as_str);
    let backend: Backend = args.get(2).map_or("cpu", String::as_str).parse()?;
    let runs: usize = args.get(3).map_or(Ok(40), |s| s.parse())?;
    let model = Model::load(path)?;
    let mut bare = model.clone();
    bare.meta.guard = None;
    let config = EngineConfig { height: 240, width: 320, backend, softmax: true, ..Default::default() };
    let mut guarded = Engine::new(&model, &EngineConfig { features: true, ..config.clone() })?;
    let mut plain = Engine::new(&bare, &config)?;
    let rgb: Vec<u8> = (0..240 * 320 * 3).map(|i| (i * 7 % 251) as u8).collect();
    let mut out = vec![0f32; 240 * 320 * 3];
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for i in 0..runs + 4 {
        for (engine, times) in [(&mut guarded, &mut a), (&mut plain, &mut b)] {
            let t = std::time::Instant::now();
            engine.run_rgb8(&rgb, 320 * 3, &mut out)?;
            if i >= 4 {
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (g, p) = (median(&mut a), median(&mut b));
    println!(
        "{} at 240x320: with the guard {g:.2} ms, without {p:.2} ms median over {runs} alternating runs: +{:.2} ms ({:+.1} %)",
        guarded.device(),
        g - p,
        100.0 * (g - p) / p
    );
    Ok(())
}
