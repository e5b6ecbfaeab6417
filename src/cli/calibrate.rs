//! `safeuav calibrate`: the softmax temperature and the out-of-domain guard of a model, fitted on
//! synth splits and written into a copy of the model file's metadata.

use super::{note, out};
use safeuav::{Error, Model, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model file to calibrate (HVO, hazard or depth).
    #[arg(long)]
    model: PathBuf,
    /// The validation splits (one or more folders): the temperature is fitted on them, and the
    /// guard's threshold set so that at most --refuse of each folder's frames are refused. Give every world the
    /// model was trained on: a guard fitted on one refuses the others.
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Frames the guard's Gaussian is fitted on (training splits, one or more folders; default:
    /// the first half of each --data folder, the threshold then set on the second halves).
    #[arg(long, num_args = 1..)]
    fit: Vec<PathBuf>,
    /// Pictures that are not aerial views (folders with an `ood.json`, as `tools/guard/make_ood.py`
    /// and `tools/guard/real_fourth.py` write): the guard then learns an outlier head that refuses
    /// their like, beside the distance; each folder weighs the same in its fit, however many
    /// pictures it holds. Not the pictures it will be measured on.
    #[arg(long, num_args = 1..)]
    outliers: Vec<PathBuf>,
    /// Real aerial frames (folders with an `ood.json`, as `tools/guard/real_fourth.py` writes):
    /// with --outliers, they join the training frames on the inside of the outlier head's fit
    /// (together half of the inside, each folder the same), so that a head taught real
    /// photographs as outliers does not learn to refuse a real camera's aerial frames. Not the
    /// frames it will be measured on.
    #[arg(long, num_args = 1.., requires = "outliers")]
    inliers: Vec<PathBuf>,
    /// Most frames read from each --fit folder.
    #[arg(long, default_value_t = 2000)]
    max_fit: usize,
    /// Share of each validation folder's frames the guard may refuse.
    #[arg(long, default_value_t = 0.01)]
    refuse: f64,
    /// What the temperature minimises over the validation pixels: ece (the expected calibration
    /// error eval reports) or nll (the mean negative log-likelihood).
    #[arg(long, default_value = "ece")]
    temperature_by: safeuav::calibrate::Objective,
    /// The calibrated model file to write (never the input).
    #[arg(short, long)]
    out: PathBuf,
    #[command(flatten)]
    device: super::DeviceArgs,
}

pub fn run(a: Args) -> Result<()> {
    a.device.check()?;
    let model = Model::load(&a.model)?;
    let mut io = safeuav::files::Io::default();
    io.read(&a.model);
    let mut total = 0;
    for dir in &a.data {
        let (frames, _) = safeuav::eval::dataset(dir)?;
        total += frames.len();
        io.read_all(safeuav::eval::dataset_files(dir, &frames, &["rgb", "hvo", "semantic"]));
    }
    for dir in &a.fit {
        total += safeuav::eval::dataset(dir)?.0.len().min(a.max_fit);
        io.read(dir.join("dataset.json"));
    }
    for dir in a.outliers.iter().chain(&a.inliers) {
        io.read(dir.join("ood.json"));
        let pictures: Vec<PathBuf> = safeuav::eval::domain::ood_pictures(dir)?.into_iter().flat_map(|(_, f)| f).collect();
        total += pictures.len();
        io.read_all(pictures);
    }
    io.write(&a.out, "the calibrated model (-o)").check()?;
    // The engine is built per folder at its frame size (gather does), so folders may differ in size.
    let config = a.device.config(safeuav::eval::dataset(&a.data[0])?.1, 1)?;
    let bar = indicatif::ProgressBar::new(total as u64);
    let mut fit = safeuav::calibrate::Pass::default();
    let mut val = safeuav::calibrate::Pass::default();
    for dir in &a.data {
        let mut pass = safeuav::calibrate::gather(&model, dir, &config, usize::MAX, true, &|| bar.inc(1))?;
        if a.fit.is_empty() {
            if pass.features.len() < 4 {
                return Err(Error::InvalidArgument(format!(
                    "{}: at least 4 frames are needed to fit on half and check on the other",
                    dir.display()
                )));
            }
            let second = pass.features.split_off(pass.features.len() / 2);
            fit.features.append(&mut pass.features);
            pass.features = second;
            pass.folders = vec![pass.features.len()];
        }
        val.append(pass);
    }
    for dir in &a.fit {
        fit.append(safeuav::calibrate::gather(&model, dir, &config, a.max_fit, false, &|| bar.inc(1))?);
    }
    let size = safeuav::eval::dataset(&a.data[0])?.1;
    let (outliers, skipped) = safeuav::calibrate::gather_pictures(&model, &a.outliers, &config, size, &|| bar.inc(1))?;
    let (inliers, skipped_in) = safeuav::calibrate::gather_pictures(&model, &a.inliers, &config, size, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let shown = |dirs: &[PathBuf]| dirs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>();
    let provenance = serde_json::json!({
        "command": format!("safeuav calibrate {}", std::env::args().skip(2).collect::<Vec<_>>().join(" ")),
        "data": shown(&a.data),
        "fit": if a.fit.is_empty() { serde_json::Value::Null } else { shown(&a.fit).into() },
        "refuse": a.refuse,
        "outliers": shown(&a.outliers),
        "inliers": shown(&a.inliers),
    });
    let c = safeuav::calibrate::calibrate(
        &model,
        safeuav::calibrate::Sets { fit: &fit, val: &val, inliers: &inliers, outliers: &outliers },
        a.refuse,
        a.temperature_by,
        provenance,
    )?;
    let dtype = model.dtype();
    c.model.save(&a.out, dtype)?;
    if let (Some(t), Some((before, after)), Some((e0, e1))) = (c.temperature, c.nll, c.ece) {
        out!(
            "temperature {t:.4} (validation NLL {before:.4} -> {after:.4}, ECE {e0:.4} -> {e1:.4} over {} pixels)",
            val.samples.truth.len()
        )?;
    }
    let g = c.model.meta.guard.as_ref().ok_or_else(|| Error::InvalidArgument("calibrate: no guard was fitted".into()))?;
    out!(
        "guard: {} features, fitted on {} frames, threshold {:.3} refusing {:.1} % of {} validation frames",
        g.dim,
        fit.features.len(),
        g.threshold,
        100.0 * c.refused,
        val.features.len()
    )?;
    if let Some(o) = &g.outlier {
        let per: Vec<String> = outliers.iter().zip(&a.outliers).map(|(g, d)| format!("{} of {}", g.len(), d.display())).collect();
        out!(
            "outlier head: fitted against {} ({skipped} featureless or colourless left out: the engine refuses them anyway), logit threshold {:.3}",
            per.join(", "),
            o.threshold
        )?;
        for (group, dir) in inliers.iter().zip(&a.inliers) {
            // Measured on the frames it was fitted with: a floor on what it refuses of their like.
            let refused = group.iter().filter(|f| !g.judge(f).in_domain).count();
            out!("  inliers: {} of {} ({skipped_in} left out in all), {refused} of them refused", group.len(), dir.display())?;
        }
    }
    for (dir, r) in a.data.iter().zip(&c.refused_per_folder) {
        out!("  {:.1} % of {}", 100.0 * r, dir.display())?;
    }
    note!("wrote {}", a.out.display());
    Ok(())
}
