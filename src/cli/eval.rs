//! `safeuav eval`: the paper's metrics of a model on a dataset in the `synth` layout.

use super::{note, out};
use safeuav::eval::{corrupt::Corruption, evaluate, EvalOptions, Report};
use safeuav::{Error, Model, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model file (depth or HVO).
    #[arg(long)]
    model: PathBuf,
    /// The dataset folder: dataset.json, rgb/, and hvo/ or depth/ for the ground truth.
    #[arg(long)]
    data: PathBuf,
    /// A second model fed with the frame and the first model's output (two-stage), evaluated on HVO.
    #[arg(long)]
    stage2: Option<PathBuf>,
    #[command(flatten)]
    device: super::DeviceArgs,
    /// Also write the metrics as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Evaluate landing sites instead (HVO model; needs camera/ and depth/): is the first site
    /// truly safe, and is there none where no area is.
    #[arg(long)]
    landing: bool,
    /// Clearance radius for --landing, metres [default: 1.5].
    #[arg(long)]
    radius_m: Option<f32>,
    /// For --landing without --depth-model: the clearance margin over flat ground below the pose
    /// (a site must clear radius x (1 + margin)) [default: 0.1].
    #[arg(long)]
    flat_ground_margin: Option<f32>,
    /// For --landing: least clearance in pixels of a site measured in metres: a disc of fewer pixels is no
    /// evidence of clearance, however many metres its pixels span (far from the camera) [default: 3].
    #[arg(long)]
    min_radius_px: Option<f32>,
    /// For --landing with --depth-model: the steepest local slope of a safe pixel, degrees (the
    /// site's plane over its disc must be within 10°; predicted depth is too noisy for that test
    /// per pixel) [default: 30].
    #[arg(long)]
    max_pixel_slope: Option<f32>,
    /// For --landing: a hazard model whose no-land map (water, roads, vehicles, people) rules
    /// pixels out, as in `land --hazard-model`.
    #[arg(long)]
    hazard_model: Option<PathBuf>,
    /// For --landing with --hazard-model: the largest P(no-land) of a safe pixel, as in
    /// `land --max-no-land` [default: the lander's, 0.5].
    #[arg(long)]
    max_no_land: Option<f32>,
    /// For --landing: the least confidence of a site, as in `land --min-confidence` [default:
    /// the lander's, 0.1].
    #[arg(long)]
    min_confidence: Option<f32>,
    /// For --landing: the least radius in pixels of the vehicle's disc where a site is centred, as
    /// in `land --min-disc-px` [default: the lander's, 1.5].
    #[arg(long)]
    min_disc_px: Option<f32>,
    /// For --landing on world v2 data: count a site unsafe when its disc reaches water (with
    /// --unsafe-classes, any of those semantic classes), although HVO calls water H.
    #[arg(long)]
    semantic: bool,
    /// For --landing --semantic: the semantic classes counted unsafe, comma-separated (default water).
    #[arg(long)]
    unsafe_classes: Option<String>,
    /// Measure the out-of-domain guard instead: the model's domain scores on --data (in the
    /// domain) against the pictures of these folders (each with an ood.json: make_ood.py,
    /// the ood_views example): shares refused and AUROC. Repeatable.
    #[arg(long)]
    ood: Vec<PathBuf>,
    /// Corrupt every frame first (robustness): NAME:1 or NAME:2 with NAME blur, noise, jpeg,
    /// brightness, contrast or fog; `all` runs the clean frames and every corruption at both
    /// strengths and prints the table.
    #[arg(long)]
    corrupt: Option<String>,
    /// Draw the reliability diagram of the class probabilities (accuracy against confidence) into
    /// this PNG.
    #[arg(long)]
    reliability: Option<PathBuf>,
    /// For --landing: a depth model whose depth the sites are measured on (slope, roughness and
    /// metres from it) instead of the flat ground below the camera's pose.
    #[arg(long)]
    depth_model: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    // Options that only --landing reads are refused without it: silently ignored they would
    // make a user believe the figures used them.
    if !a.landing {
        let given = [
            ("--radius-m", a.radius_m.is_some()),
            ("--flat-ground-margin", a.flat_ground_margin.is_some()),
            ("--min-radius-px", a.min_radius_px.is_some()),
            ("--max-pixel-slope", a.max_pixel_slope.is_some()),
            ("--hazard-model", a.hazard_model.is_some()),
            ("--max-no-land", a.max_no_land.is_some()),
            ("--min-confidence", a.min_confidence.is_some()),
            ("--min-disc-px", a.min_disc_px.is_some()),
            ("--semantic", a.semantic),
        ];
        if let Some((flag, _)) = given.iter().find(|(_, g)| *g) {
            return Err(Error::InvalidArgument(format!("{flag} is for --landing; without it eval reports the HVO/depth metrics")));
        }
    }
    a.device.check()?;
    let model = Model::load(&a.model)?;
    let second = a.stage2.as_deref().map(Model::load).transpose()?;
    if a.landing && a.stage2.is_some() {
        return Err(Error::InvalidArgument("--stage2 evaluates HVO maps; with --landing give the depth model as --depth-model".into()));
    }
    if !a.landing && a.depth_model.is_some() {
        return Err(Error::InvalidArgument("--depth-model is for --landing; a two-stage HVO evaluation takes --stage2".into()));
    }
    let (frames, size) = safeuav::eval::dataset(&a.data)?;
    // The report's file is checked first (not after minutes of work), against every file read.
    if a.json.is_some() || a.reliability.is_some() {
        let mut io = safeuav::files::Io::default();
        io.read(&a.model).read_all(&a.stage2).read_all(&a.depth_model).read_all(&a.hazard_model);
        io.read_all(safeuav::eval::dataset_files(&a.data, &frames, &["rgb", "hvo", "depth", "camera", "semantic"]));
        if let Some(json) = &a.json {
            io.write(json, "the --json file");
        }
        if let Some(png) = &a.reliability {
            io.write(png, "the --reliability picture");
        }
        io.check()?;
    }
    let corruptions: Vec<Option<Corruption>> = match a.corrupt.as_deref() {
        None => vec![None],
        Some("all") => std::iter::once(None)
            .chain(safeuav::eval::corrupt::KINDS.iter().flat_map(|&kind| (1..=2).map(move |strength| Some(Corruption { kind, strength }))))
            .collect(),
        Some(c) => vec![Some(c.parse()?)],
    };
    if a.landing && a.corrupt.is_some() {
        return Err(Error::InvalidArgument("--corrupt is for the model metrics; --landing measures sites on clean frames".into()));
    }
    let bar = indicatif::ProgressBar::new(frames.len() as u64);
    if frames.len() < 2 {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let value = if !a.ood.is_empty() {
        let r = safeuav::eval::domain::evaluate(&model, &a.data, &a.ood, &a.device.config(size, 1)?, &|| bar.inc(1))?;
        bar.finish_and_clear();
        let head = r.outlier_threshold.map_or(String::new(), |t| format!(", outlier head's logit threshold {t:.3}"));
        out!("guard threshold {:.3}{head}: {} in-domain frames, {:.1} % refused", r.threshold, r.frames, 100.0 * r.refused)?;
        for (kind, n, refused, auroc) in &r.kinds {
            out!("  {kind:<10} {n:>5} pictures, {:>5.1} % refused, AUROC {auroc:.4}", 100.0 * refused)?;
        }
        out!("  all        AUROC {:.4}", r.auroc)?;
        serde_json::to_value(&r)
    } else if a.landing {
        if a.max_no_land.is_some() && a.hazard_model.is_none() {
            return Err(Error::InvalidArgument("--max-no-land thresholds a hazard model's map: give --hazard-model too".into()));
        }
        let d = safeuav::landing::LandingParams::default();
        let params = safeuav::landing::LandingParams {
            radius_m: a.radius_m.unwrap_or(d.radius_m),
            flat_ground_margin: a.flat_ground_margin.unwrap_or(d.flat_ground_margin),
            min_radius_px: a.min_radius_px.unwrap_or(d.min_radius_px),
            max_pixel_slope_deg: a.max_pixel_slope.unwrap_or(d.max_pixel_slope_deg),
            max_no_land: a.max_no_land.unwrap_or(d.max_no_land),
            min_confidence: a.min_confidence.unwrap_or(d.min_confidence),
            min_disc_px: a.min_disc_px.unwrap_or(d.min_disc_px),
            ..d
        };
        let depth_model = a.depth_model.as_deref().map(Model::load).transpose()?;
        let hazard_model = a.hazard_model.as_deref().map(Model::load).transpose()?;
        let unsafe_classes = unsafe_codes(a.semantic, a.unsafe_classes.as_deref())?;
        let models = safeuav::landing::Models { hvo: &model, depth: depth_model.as_ref(), hazard: hazard_model.as_ref() };
        let r = safeuav::landing::eval::evaluate(models, &a.data, &a.device.config(size, 1)?, params, &unsafe_classes, &|| bar.inc(1))?;
        bar.finish_and_clear();
        r.warnings.iter().for_each(|w| note!("warning: {w}"));
        if r.out_of_domain > 0 {
            let by = r.refused_by;
            out!(
                "  {} frame(s) refused as out of a model's domain (no site): by the HVO model's guard {}, the depth model's {}, the hazard model's {}",
                r.out_of_domain,
                by.hvo,
                by.depth,
                by.hazard
            )?;
        }
        if !r.unsafe_classes.is_empty() {
            let names: Vec<&str> = r.unsafe_classes.iter().map(|&c| safeuav::synth::semantic::NAMES[c as usize]).collect();
            out!(
                "  unsafe classes {} count as not H; first site's disc reaches one in {} frame(s){}",
                names.join(","),
                r.top_reaches_unsafe_class,
                if r.hazard_model { " (with the hazard model)" } else { " (without a hazard model)" }
            )?;
        }
        out!("  confidence by decile (mean confidence -> share truly safe, sites):")?;
        for (c, safe, n) in &r.confidence_deciles {
            let verdict = if *safe >= c - 0.05 { "ok" } else { "OVERCONFIDENT" };
            out!("    {c:.3} -> {safe:.3} ({n}) {verdict}")?;
        }
        if let Some(png) = &a.reliability {
            let bins: Vec<(f64, f64, u64)> = r.confidence_deciles.iter().map(|&(c, s, n)| (c, s, n as u64)).collect();
            let img =
                safeuav::eval::reliability::diagram(&bins, 10, safeuav::eval::reliability::ece_of(&bins), "site confidence", (240, 320));
            super::infer::write_png(png, &img, 240, 320)?;
            note!("wrote {}", png.display());
        }
        let pct = |a: usize, b: usize| if b == 0 { "n/a".to_string() } else { format!("{:.1} %", 100.0 * a as f64 / b as f64) };
        out!("{} frames, clearance radius {} m", r.frames, r.radius_m)?;
        out!(
            "  frames with a truly safe area: {}; first site truly safe in {} ({}), no site in {}",
            r.with_area,
            r.top_safe,
            pct(r.top_safe, r.with_area),
            r.missed
        )?;
        out!("  frames without one: {}; no site in {} ({})", r.without_area, r.none_when_none, pct(r.none_when_none, r.without_area))?;
        out!("  all sites truly safe: {} of {} ({})", r.all_sites_safe, r.all_sites, pct(r.all_sites_safe, r.all_sites))?;
        out!("  extraction {:.2} ms/frame median, {:.2} ms max", r.extract_ms_median, r.extract_ms_max)?;
        serde_json::to_value(&r)
    } else {
        bar.set_length((frames.len() * corruptions.len()) as u64);
        let mut reports = Vec::new();
        for c in &corruptions {
            let report =
                evaluate(&model, second.as_ref(), &a.data, &a.device.config(size, 1)?, &EvalOptions { corruption: *c }, &|| bar.inc(1))?;
            bar.suspend(|| {
                report.warnings.iter().for_each(|w| note!("warning: {w}"));
                print(&report)
            })?;
            reports.push(report);
        }
        bar.finish_and_clear();
        if let (Some(png), Some(r)) = (&a.reliability, reports[0].reliability.as_ref()) {
            let label = format!("t {:.2}", r.temperature);
            let img = safeuav::eval::reliability::diagram(&r.bins, safeuav::eval::reliability::BINS, r.ece, &label, (240, 320));
            super::infer::write_png(png, &img, 240, 320)?;
            note!("wrote {}", png.display());
        }
        if reports.len() > 1 {
            robustness_table(&reports)?;
            serde_json::to_value(&reports)
        } else {
            serde_json::to_value(&reports[0])
        }
    };
    if let Some(path) = &a.json {
        let value = value.map_err(|e| Error::InvalidArgument(format!("the report does not serialise: {e}")))?;
        safeuav::files::write_atomic(path, format!("{value:#}").as_bytes())?;
        note!("wrote {}", path.display());
    }
    Ok(())
}

/// The semantic codes of `--semantic [--unsafe-classes a,b]`.
fn unsafe_codes(semantic: bool, names: Option<&str>) -> Result<Vec<u8>> {
    if !semantic {
        if names.is_some() {
            return Err(Error::InvalidArgument("--unsafe-classes is for --semantic".into()));
        }
        return Ok(Vec::new());
    }
    names
        .unwrap_or("water")
        .split(',')
        .map(|n| {
            let n = n.trim();
            safeuav::synth::semantic::NAMES.iter().position(|&k| k == n).map(|c| c as u8).ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "--unsafe-classes: '{n}' is not a semantic class ({})",
                    safeuav::synth::semantic::NAMES.join(", ")
                ))
            })
        })
        .collect()
}

/// mIoU per corruption against the clean frames', as the robustness table.
fn robustness_table(reports: &[Report]) -> Result<()> {
    let miou = |r: &Report| r.hvo.as_ref().or(r.hazard.as_ref()).map(|m| m.miou);
    let meters = |r: &Report| r.depth.as_ref().map(|d| d.meters);
    let clean = &reports[0];
    out!("robustness ({} frames): corruption | mIoU | ratio to clean | depth metres", clean.frames)?;
    let (mut sum, mut n) = (0.0, 0);
    for r in reports {
        let m = miou(r);
        let ratio = match (m, miou(clean)) {
            (Some(a), Some(b)) if b > 0.0 => format!("{:.3}", a / b),
            _ => "-".into(),
        };
        if let (Some(a), Some(_), true) = (m, miou(clean), r.corruption.is_some()) {
            sum += a;
            n += 1;
        }
        out!(
            "  {:<14} {:>8} {:>8} {:>10}",
            r.corruption.as_deref().unwrap_or("clean"),
            m.map_or("-".into(), |v| format!("{v:.4}")),
            ratio,
            meters(r).map_or("-".into(), |v| format!("{v:.2}"))
        )?;
    }
    if let (true, Some(b)) = (n > 0, miou(clean)) {
        out!("  mean corrupted mIoU {:.4} = {:.3} x clean", sum / n as f64, sum / n as f64 / b)?;
    }
    Ok(())
}

fn print(r: &Report) -> Result<()> {
    let corrupt = r.corruption.as_ref().map_or(String::new(), |c| format!(", corrupted {c}"));
    out!("{} frames of {}x{} on {} in {:.1} s{corrupt}", r.frames, r.size.0, r.size.1, r.device, r.seconds)?;
    if let Some(m) = &r.hazard {
        let n = safeuav::model::HAZARD_CLASSES;
        out!(
            "hazard mIoU {:.4}  pixel accuracy {:.4}  IoU {} {:.4}  {} {:.4}  {} {:.4}",
            m.miou,
            m.pixel_accuracy,
            n[0],
            m.iou[0],
            n[1],
            m.iou[1],
            n[2],
            m.iou[2]
        )?;
    }
    if let Some(m) = &r.hvo {
        out!(
            "HVO   accuracy {:.4}  precision {:.4}  recall {:.4}  mIoU {:.4}  (means over H, V, O, as the paper)",
            m.accuracy,
            m.precision,
            m.recall,
            m.miou
        )?;
        out!("      pixel accuracy {:.4}  IoU H {:.4}  V {:.4}  O {:.4}", m.pixel_accuracy, m.iou[0], m.iou[1], m.iou[2])?;
        out!("      confusion (rows true H/V/O; columns predicted H, V, O, unknown):")?;
        for (name, row) in ["H", "V", "O"].iter().zip(&m.confusion) {
            out!("        {name} {:>12} {:>12} {:>12} {:>8}", row[0], row[1], row[2], row[3])?;
        }
    }
    if let Some(m) = &r.hvo_hazards_not_h {
        out!(
            "      against the trained target (a hazard's pixels never H): mIoU {:.4}  pixel accuracy {:.4}  IoU H {:.4}  V {:.4}  O {:.4}",
            m.miou,
            m.pixel_accuracy,
            m.iou[0],
            m.iou[1],
            m.iou[2]
        )?;
    }
    if let Some(rel) = &r.reliability {
        out!("      calibration: ECE {:.4} (15 bins, top label) at temperature {:.3}", rel.ece, rel.temperature)?;
    }
    if let Some(rel) = &r.reliability_hazards_not_h {
        out!("      against the trained target (a hazard's pixels never H): ECE {:.4}", rel.ece)?;
    }
    if let Some(shares) = &r.read_h_by_semantic {
        let parts: Vec<String> = shares.iter().filter(|s| s.pixels > 0).map(|s| format!("{} {:.2} %", s.class, 100.0 * s.read_h)).collect();
        out!("      read as H, by true semantic class: {}", parts.join(", "))?;
    }
    if r.sky_pixels > 0 {
        out!("      sky: {} pixels, left out of the depth metrics", r.sky_pixels)?;
    }
    if let Some(d) = &r.depth {
        out!(
            "depth RMSE (normalised by F = {}) {:.5}  meters {:.3} m ({:.2} % of the mean depth {:.1} m)  AbsRel {:.4}  delta<1.25 {:.4}",
            d.factor,
            d.rmse_normalised,
            d.meters,
            100.0 * d.meters / d.mean_truth_m.max(1e-9),
            d.mean_truth_m,
            d.abs_rel,
            d.delta_1_25
        )?;
    }
    Ok(())
}
