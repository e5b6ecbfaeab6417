#!/usr/bin/env python3
"""Which out-of-domain score to build into the engine: candidate per-frame scores of an HVO model,
measured in PyTorch on in-domain synth frames against the pictures of make_ood.py.

    V/bin/python tools/guard/measure.py --model weights/small-hvo.safetensors --fit TRAIN_DIR \\
        --val VAL_DIR --test TEST_DIR --ood target/ood [--json out.json]

Scores (higher = further from the training domain):
  msp        1 - the frame's mean max-softmax probability
  entropy    mean per-pixel entropy of the softmax
  energy     mean per-pixel -logsumexp(logits)
  maha-sum   Mahalanobis distance of the bottleneck sum's per-channel means (128 values, a
             Gaussian fitted on --fit frames, shrunk covariance)
  maha-sum2  the same on per-channel means and standard deviations (256 values)
  maha-up1   the same on the last decoder block's per-channel means and standard deviations (32)
For each: AUROC (synth test against every OOD kind and each kind alone), and the share of test
frames refused at the threshold that refuses 1 % of the validation frames.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from safetensors.torch import load_file

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "fixtures"))
from make_golden import Small  # noqa: E402


def load_model(path):
    sd = {k: v.float() for k, v in load_file(path).items()}
    cout = sd["finalConv.weight"].shape[0]
    cin = sd["down1.weight"].shape[1]
    m = Small(cin, cout)
    m.load_state_dict(sd)
    return m.eval()


def taps(m, x):
    """The Small net's forward pass on x [N, C, H, W], keeping what the guard pools: the first
    conv's output, the bottleneck (the dilated convs' sum), the last decoder block, and the logits."""
    y1 = F.relu(m.down1(x))
    y2 = F.relu(m.down2(F.relu(m.down1pool(y1))))
    y3 = F.relu(m.down3(F.relu(m.down2pool(y2))))
    t, s = F.relu(m.down3pool(y3)), 0
    for i in range(6):
        t = F.relu(getattr(m, f"dilate{i + 1}")(t))
        s = s + t
    up = lambda tr, t, y: F.pad(F.relu(tr(t)), (0, 1, 0, 1)) + y
    u3 = F.relu(m.up3(up(m.up3_tr, s, y3)))
    u2 = F.relu(m.up2(up(m.up2_tr, u3, y2)))
    u1 = F.relu(m.up1(up(m.up1_tr, u2, y1)))
    return y1, s, u1, m.finalConv(u1)


def features(m, x):
    """Logits and the pooled features of one batch x [N, H, W, 3] in [0, 1]."""
    _, s, u1, logits = taps(m, x.permute(0, 3, 1, 2))
    logits = logits.permute(0, 2, 3, 1)
    pool = lambda t: (t.mean((2, 3)), t.std((2, 3)))
    (sm, ss), (um, us) = pool(s), pool(u1)
    return logits, {"maha-sum": sm, "maha-sum2": torch.cat([sm, ss], 1), "maha-up1": torch.cat([um, us], 1)}


def frames_of(folder):
    if os.path.exists(os.path.join(folder, "dataset.json")):
        with open(os.path.join(folder, "dataset.json")) as f:
            return [os.path.join(folder, "rgb", n + ".png") for n in json.load(f)["frames"]]
    with open(os.path.join(folder, "ood.json")) as f:
        kinds = json.load(f)["kinds"]
    return {k: [os.path.join(folder, p) for p in v] for k, v in kinds.items()}


def scores_of(m, paths, batch=8):
    out = {k: [] for k in ("msp", "entropy", "energy")}
    feats = {}
    with torch.no_grad():
        for i in range(0, len(paths), batch):
            x = torch.from_numpy(np.stack([np.asarray(Image.open(p).convert("RGB").resize((320, 240)), dtype=np.float32) / 255 for p in paths[i:i + batch]]))
            logits, f = features(m, x)
            p = logits.softmax(-1)
            out["msp"] += (1 - p.max(-1).values.mean((1, 2))).tolist()
            out["entropy"] += (-(p * p.clamp_min(1e-12).log()).sum(-1).mean((1, 2))).tolist()
            out["energy"] += (-torch.logsumexp(logits, -1).mean((1, 2))).tolist()
            for k, v in f.items():
                feats.setdefault(k, []).append(v)
    return {k: np.array(v) for k, v in out.items()}, {k: torch.cat(v).numpy().astype(np.float64) for k, v in feats.items()}


def fit_gaussian(x):
    mean = x.mean(0)
    cov = np.cov(x - mean, rowvar=False)
    # Shrinkage towards the diagonal: few frames for many dimensions.
    cov = 0.9 * cov + 0.1 * np.diag(np.diag(cov)) + 1e-6 * np.eye(len(mean))
    return mean, np.linalg.inv(cov)


def maha(x, g):
    d = x - g[0]
    return np.sqrt(np.einsum("ij,jk,ik->i", d, g[1], d))


def auroc(inside, outside):
    """P(score of an OOD picture > score of an in-domain frame), ties half."""
    a, b = np.asarray(inside), np.asarray(outside)
    gt = (b[:, None] > a[None, :]).mean()
    eq = (b[:, None] == a[None, :]).mean()
    return float(gt + 0.5 * eq)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--fit", required=True, help="frames the feature statistics are fitted on (a training split)")
    ap.add_argument("--val", required=True, help="frames the threshold is set on (1 % refused)")
    ap.add_argument("--test", required=True, help="in-domain frames measured (held out)")
    ap.add_argument("--ood", required=True, help="make_ood.py's folder")
    ap.add_argument("--max-fit", type=int, default=1000)
    ap.add_argument("--json")
    a = ap.parse_args()
    torch.set_num_threads(2)
    m = load_model(a.model)
    fit_s, fit_f = scores_of(m, frames_of(a.fit)[:a.max_fit])
    val_s, val_f = scores_of(m, frames_of(a.val))
    test_s, test_f = scores_of(m, frames_of(a.test))
    ood = {k: scores_of(m, v) for k, v in frames_of(a.ood).items()}
    results = {}
    for name in ["msp", "entropy", "energy", "maha-sum", "maha-sum2", "maha-up1"]:
        if name.startswith("maha"):
            g = fit_gaussian(fit_f[name])
            score = lambda s, f: maha(f[name], g)
        else:
            score = lambda s, f: s[name]
        v, t = score(val_s, val_f), score(test_s, test_f)
        threshold = float(np.quantile(v, 0.99))
        per = {k: auroc(t, score(*o)) for k, o in ood.items()}
        every = np.concatenate([score(*o) for o in ood.values()])
        refused = {k: float((score(*o) > threshold).mean()) for k, o in ood.items()}
        results[name] = {"auroc": auroc(t, every), "test_refused": float((t > threshold).mean()), "threshold": threshold,
                         "auroc_per_kind": per, "ood_refused_per_kind": refused}
        print(f"{name:10s} AUROC {results[name]['auroc']:.4f}  test refused {100 * results[name]['test_refused']:.1f} %  "
              + " ".join(f"{k} {per[k]:.3f}/{100 * refused[k]:.0f}%" for k in per), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"model": a.model, "fit": a.fit, "val": a.val, "test": a.test, "ood": a.ood, "scores": results}, f, indent=1)


if __name__ == "__main__":
    main()
