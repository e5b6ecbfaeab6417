#!/usr/bin/env python3
"""Plots training curves from train.py --log files into one PNG (weights/training.png).

    V/bin/python tools/train/plot.py --out weights/training.png weights/logs/small-hvo.log.json \\
        weights/logs/small-depth.log.json+weights/logs/small-depth-more.log.json+weights/logs/small-depth-5k-a.log.json+weights/logs/small-depth-5k-b.log.json+weights/logs/small-depth-5k-c.log.json:5+weights/logs/small-depth-5k-d.log.json \
        weights/logs/small-rgbd-hvo.log.json

An argument A+B joins the epochs of B (a run started from A's weights with --init) after A's;
A:N keeps A's first N epochs (a run stopped and continued from its best epoch N).
"""
import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("logs", nargs="+")
    a = ap.parse_args()
    fig, axes = plt.subplots(2, len(a.logs), figsize=(4.2 * len(a.logs), 6.5), squeeze=False)
    for col, arg in enumerate(a.logs):
        epochs, task = [], None
        for part in arg.split("+"):
            path, _, keep = part.partition(":")
            with open(path) as f:
                log = json.load(f)
            task = log["args"]["task"]
            epochs += log["epochs"][: int(keep)] if keep else log["epochs"]
        x = list(range(1, len(epochs) + 1))
        top, bottom = axes[0][col], axes[1][col]
        top.plot(x, [e["train_loss"] for e in epochs], label="train")
        top.plot(x, [e["val_loss"] for e in epochs], label="validation")
        top.set_yscale("log")
        top.set_title(f"Small {task}: loss ({'L2 on depth / F' if task == 'depth' else 'cross-entropy'})")
        top.set_xlabel("epoch")
        top.legend()
        if task == "depth":
            bottom.plot(x, [e["val_meters"] for e in epochs], color="C2")
            bottom.set_title("validation mean absolute error (m)")
        else:
            bottom.plot(x, [e["val_miou"] for e in epochs], color="C2", label="mIoU")
            bottom.plot(x, [e["val_pixel_accuracy"] for e in epochs], color="C3", label="pixel accuracy")
            bottom.set_title("validation")
            bottom.legend()
        bottom.set_xlabel("epoch")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(a.out, dpi=80)


if __name__ == "__main__":
    main()
