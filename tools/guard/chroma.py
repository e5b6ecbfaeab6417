#!/usr/bin/env python3
"""Mean chroma of the frames in folders: the measure of the guard's colourless test
(`guard::MIN_CHROMA`, docs/GUARD.md): per pixel the largest of R, G, B less the smallest, averaged
over the frame, 0-255. Prints per folder the frames, the least mean chroma and its frame, the 1st
percentile and the median, and how many frames are below the threshold.

    python3 tools/guard/chroma.py DIR [DIR ...] [--threshold 1.0] [--every N]

A dataset folder (with rgb/) is read from rgb/; any other folder is searched for .png and .jpg.
Needs numpy and Pillow.
"""
import argparse
import pathlib

import numpy as np
from PIL import Image


def frames(folder: pathlib.Path):
    root = folder / "rgb" if (folder / "rgb").is_dir() else folder
    return sorted(p for p in root.rglob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg"))


def chroma_of(rgb) -> float:
    """The mean chroma of an RGB8 array [H, W, 3] (guard::chroma_rgb8)."""
    a = np.asarray(rgb).astype(np.int16)
    return float((a.max(axis=2) - a.min(axis=2)).mean())


def mean_chroma(path: pathlib.Path) -> float:
    return chroma_of(Image.open(path).convert("RGB"))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="+", type=pathlib.Path)
    ap.add_argument("--threshold", type=float, default=1.0, help="guard::MIN_CHROMA")
    ap.add_argument("--every", type=int, default=1, help="every Nth frame only (large training sets)")
    a = ap.parse_args()
    for d in a.dirs:
        paths = frames(d)[:: max(a.every, 1)]
        if not paths:
            raise SystemExit(f"{d}: no .png or .jpg frames")
        m = sorted((mean_chroma(p), p.name) for p in paths)
        v = np.array([x for x, _ in m])
        below = sum(x < a.threshold for x in v)
        print(f"{d}: {len(m)} frames, least {m[0][0]:.2f} ({m[0][1]}), 1st percentile {np.percentile(v, 1):.2f}, "
              f"median {np.median(v):.2f}, below {a.threshold}: {below}")


if __name__ == "__main__":
    main()
