#!/usr/bin/env python3
"""How much of a depth model's error is its scale: per frame, the median ratio of predicted to true
depth, and the mean absolute error before and after dividing the prediction by that ratio, by the
camera's altitude band. A net that sees one frame cannot always tell 40 m from 120 m (the same
field at twice the height looks much the same); this measures how much of its error that is.

    V/bin/python tools/train/depth_scale.py --model weights/small-depth.safetensors --data v2-test --frames 300

Sky pixels (world v2 semantic "sky") and rays that meet nothing are left out, as `safeuav eval`
leaves them out of its depth metrics. --json writes the table.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from train import Small, as_input, read_state  # noqa: E402  (one definition of the net and its input)

BANDS = [(0, 50), (50, 100), (100, 200), (200, 1e9)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a Small depth model: .safetensors (the engine's) or .pth")
    ap.add_argument("--data", required=True, help="a synth dataset folder (rgb/, depth/, camera/)")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--depth-scale", type=float, default=500.0, help="metres per output unit")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    info = json.load(open(os.path.join(a.data, "dataset.json")))
    sky = info["semantic_classes"].index("sky") if "semantic_classes" in info else None
    model = Small(3, 1)
    model.load_state_dict(read_state(a.model))
    model.eval()
    rows = []
    for name in info["frames"][:a.frames]:
        rgb = np.array(Image.open(os.path.join(a.data, "rgb", name + ".png")).convert("RGB"))
        truth = np.load(os.path.join(a.data, "depth", name + ".npy")).astype(np.float32)
        altitude = json.load(open(os.path.join(a.data, "camera", name + ".json")))["altitude"]
        with torch.no_grad():
            pred = model(as_input(torch.from_numpy(rgb[None]), None))[0, ..., 0].numpy() * a.depth_scale
        known = np.isfinite(truth) & (pred > 0)
        if sky is not None:
            known &= np.asarray(Image.open(os.path.join(a.data, "semantic", name + ".png"))) != sky
        if not known.any():
            continue
        p, t = pred[known], truth[known]
        ratio = float(np.median(p / t))
        rows.append({"frame": name, "altitude_m": altitude, "mean_depth_m": float(t.mean()), "ratio": ratio,
                     "mae_m": float(np.abs(p - t).mean()), "mae_rescaled_m": float(np.abs(p / ratio - t).mean()),
                     "abs_rel": float((np.abs(p - t) / t).mean())})
    table = []
    for lo, hi in BANDS + [(0, 1e9)]:
        band = [r for r in rows if lo <= r["altitude_m"] < hi]
        if not band:
            continue
        ratios = np.array([r["ratio"] for r in band])
        entry = {"altitude_m": f"{lo}-{hi:g}" if hi < 1e9 else (f">= {lo}" if lo else "all"), "frames": len(band),
                 "mean_depth_m": np.mean([r["mean_depth_m"] for r in band]),
                 "mae_m": np.mean([r["mae_m"] for r in band]),
                 "mae_rescaled_m": np.mean([r["mae_rescaled_m"] for r in band]),
                 "abs_rel": np.mean([r["abs_rel"] for r in band]),
                 "ratio_p10_p50_p90": [float(v) for v in np.percentile(ratios, [10, 50, 90])]}
        table.append(entry)
        print(f"altitude {entry['altitude_m']:>8} m: {len(band):4d} frames, mean depth {entry['mean_depth_m']:6.1f} m, "
              f"MAE {entry['mae_m']:6.1f} m, after each frame's scale {entry['mae_rescaled_m']:6.1f} m, AbsRel "
              f"{entry['abs_rel']:.3f}, predicted/true per frame p10/p50/p90 "
              + " / ".join(f"{v:.2f}" for v in entry["ratio_p10_p50_p90"]))
    if a.json:
        with open(a.json + ".tmp", "w") as f:
            json.dump({"model": a.model, "data": a.data, "bands": table, "frames": rows}, f, indent=1)
        os.replace(a.json + ".tmp", a.json)


if __name__ == "__main__":
    main()
