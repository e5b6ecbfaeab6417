//! Ground-level views of the synthetic world, for the out-of-domain guard's measurements (issue
//! 25): the same scenes as `safeuav synth`'s v2 frames, seen by a person (1.5 m up, looking
//! horizontally) instead of a drone. They are not aerial views: the guard should refuse them.
//!
//!     cargo run --release --example ood_views -- OUT_DIR [COUNT] [SEED]
//!
//! Writes `OUT_DIR/street_NNN.png` (240x320) and an `ood.json` listing them as kind `street`, the
//! layout `tools/guard/measure.py` reads.

use safeuav::synth::v2::{render_view, View};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).ok_or("usage: ood_views OUT_DIR [COUNT] [SEED]")?);
    let count: usize = args.get(2).map_or(Ok(40), |s| s.parse())?;
    let seed: u64 = args.get(3).map_or(Ok(17), |s| s.parse())?;
    std::fs::create_dir_all(out.join("street"))?;
    let mut names = Vec::new();
    for i in 0..count {
        let scene = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i as u64;
        let view = View { altitude: 1.5, tilt_deg: 90.0, heading_deg: (i as f64 * 47.0) % 360.0, hfov_deg: 65.0, roll_deg: 0.0 };
        let f = render_view(scene, (240, 320), view, scene ^ 0x5EED);
        let name = format!("street/street_{i:03}.png");
        image::save_buffer(out.join(&name), &f.rgb, 320, 240, image::ColorType::Rgb8)?;
        names.push(name);
    }
    let listing = serde_json::json!({"generator": "examples/ood_views.rs", "seed": seed, "kinds": {"street": names}});
    std::fs::write(out.join("ood.json"), serde_json::to_vec_pretty(&listing)?)?;
    println!("wrote {count} ground-level views to {}", out.display());
    Ok(())
}
