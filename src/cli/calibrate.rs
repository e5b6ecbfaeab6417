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
    /// The validation split: the temperature is fitted on it, and the guard's threshold set so
    /// that --refuse of its frames are refused.
    #[arg(long)]
    data: PathBuf,
    /// Frames the guard's Gaussian is fitted on (a training split; default: the first half of
    /// --data, the threshold then set on the second half).
    #[arg(long)]
    fit: Option<PathBuf>,
    /// Most frames read from --fit.
    #[arg(long, default_value_t = 2000)]
    max_fit: usize,
    /// Share of validation frames the guard may refuse.
    #[arg(long, default_value_t = 0.01)]
    refuse: f64,
    /// The calibrated model file to write (never the input).
    #[arg(short, long)]
    out: PathBuf,
    #[command(flatten)]
    device: super::DeviceArgs,
}

pub fn run(a: Args) -> Result<()> {
    a.device.check()?;
    let model = Model::load(&a.model)?;
    let (frames, size) = safeuav::eval::dataset(&a.data)?;
    let mut io = safeuav::files::Io::default();
    io.read(&a.model).read_all(safeuav::eval::dataset_files(&a.data, &frames, &["rgb", "hvo", "semantic"]));
    if let Some(fit) = &a.fit {
        io.read(fit.join("dataset.json"));
    }
    io.write(&a.out, "the calibrated model (-o)").check()?;
    let config = a.device.config(size, 1);
    let bar = indicatif::ProgressBar::new(0);
    let (fit, val) = match &a.fit {
        Some(dir) => {
            let n = safeuav::eval::dataset(dir)?.0.len().min(a.max_fit);
            bar.set_length((n + frames.len()) as u64);
            let fit = safeuav::calibrate::gather(&model, dir, &config, a.max_fit, false, &|| bar.inc(1))?;
            (fit, safeuav::calibrate::gather(&model, &a.data, &config, usize::MAX, true, &|| bar.inc(1))?)
        }
        None => {
            bar.set_length(frames.len() as u64);
            let mut all = safeuav::calibrate::gather(&model, &a.data, &config, usize::MAX, true, &|| bar.inc(1))?;
            if all.features.len() < 4 {
                return Err(Error::InvalidArgument(format!("{}: at least 4 frames are needed to fit on half and check on the other", a.data.display())));
            }
            let half = all.features.len() / 2;
            let second = all.features.split_off(half);
            let fit = safeuav::calibrate::Pass { features: all.features, samples: Default::default() };
            (fit, safeuav::calibrate::Pass { features: second, samples: all.samples })
        }
    };
    bar.finish_and_clear();
    let provenance = serde_json::json!({
        "command": format!("safeuav calibrate {}", std::env::args().skip(2).collect::<Vec<_>>().join(" ")),
        "data": a.data.display().to_string(),
        "fit": a.fit.as_ref().map(|p| p.display().to_string()),
        "refuse": a.refuse,
    });
    let c = safeuav::calibrate::calibrate(&model, &fit, &val, a.refuse, provenance)?;
    let dtype = model.dtype();
    c.model.save(&a.out, dtype)?;
    if let (Some(t), Some((before, after))) = (c.temperature, c.nll) {
        out!("temperature {t:.4} (validation NLL {before:.4} -> {after:.4} over {} pixels)", val.samples.truth.len())?;
    }
    let g = c.model.meta.guard.as_ref().expect("calibrate sets a guard");
    out!(
        "guard: {} features, fitted on {} frames, threshold {:.3} refusing {:.1} % of {} validation frames",
        g.dim,
        fit.features.len(),
        g.threshold,
        100.0 * c.refused,
        val.features.len()
    )?;
    note!("wrote {}", a.out.display());
    Ok(())
}
