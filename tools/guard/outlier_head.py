#!/usr/bin/env python3
"""Does a learnt outlier head help the guard, and does it learn more than the kinds it is shown?
Measured in PyTorch on the engine's 480 guard features (src/guard.rs: the first conv's output, the
bottleneck and the last decoder block; per channel the mean, the deviation and its logarithm).

    V/bin/python tools/guard/outlier_head.py --model weights/small-hvo.safetensors \\
        --fit v2-train v1-train --max-fit 1200 --val v2-val v2-val3 v1-val --test v2-test v1-test \\
        --train-ood ood-train --ood ood ood-street [--lambda 0.01 0.1]

--train-ood: make_ood.py pictures the head is fitted on (another seed than the measured ones);
--ood: the measured pictures. For each lambda: the Mahalanobis distance alone, the distance and the
head together (thresholds raised together until each --val folder refuses at most 1 %, as
`safeuav calibrate --outliers` does), and the head fitted without each kind in turn, measured on
that kind alone (how it does on a kind of picture it never saw). --grid RxC also pools the two
full-size taps per cell of an R x C grid (an experiment: the engine pools whole frames). Prints, per set, the pictures
accepted (in the domain) and the share of --test frames refused.

--real-ood (folders of real pictures that are not aerial, tools/guard/real_pictures.py --out; a
colourless one, mean chroma under 1, counts as refused, as the engine refuses it) and
--aerial (folders of real aerial frames it writes with --aerial, which a guard must take): the
heads above measured on them, then heads fitted on --train-ood plus every real kind but one,
measured on the kind left out and on the real aerial frames (how many of those they refuse).
"""
import argparse
import os
import sys

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from chroma import chroma_of  # noqa: E402
from measure import frames_of, load_model, taps  # noqa: E402


GRID = [(1, 1)]  # --grid: the full-size taps also pooled per cell of a rows x cols grid (an experiment)
CHROMA = {}  # picture path -> mean chroma (guard::chroma_rgb8), for the colourless test


def guard_features(m, paths, batch=8):
    """The engine's guard features of each picture, [n, 480] (more with --grid)."""
    out = []
    pool = lambda t: [t.mean((2, 3)), t.std((2, 3), unbiased=False), torch.log(t.std((2, 3), unbiased=False) + 1e-3)]
    rows, cols = GRID[0]

    def cells(t):
        if (rows, cols) == (1, 1):
            return pool(t)
        h, w = t.shape[2] // rows, t.shape[3] // cols
        return [f for r in range(rows) for c in range(cols) for f in pool(t[:, :, r * h:(r + 1) * h, c * w:(c + 1) * w])]
    with torch.no_grad():
        for i in range(0, len(paths), batch):
            rgb = np.stack([np.asarray(Image.open(p).convert("RGB").resize((320, 240)), dtype=np.uint8) for p in paths[i:i + batch]])
            for p, im in zip(paths[i:i + batch], rgb):
                CHROMA[p] = chroma_of(im)  # of what the net is given, as the engine measures it
            x = torch.from_numpy(rgb.astype(np.float32) / 255)
            y1, s, u1, _ = taps(m, x.permute(0, 3, 1, 2))
            out.append(torch.cat(cells(y1) + pool(s) + cells(u1), 1).numpy().astype(np.float64))
    return np.concatenate(out)


def fit_gaussian(x):
    """As guard::Guard::fit: covariance shrunk towards its diagonal by d / (d + n)."""
    n, d = x.shape
    mu = x.mean(0)
    c = np.cov(x - mu, rowvar=False)
    lam = min(max(d / (d + n), 0.05), 1.0)
    c = (1 - lam) * c + lam * np.diag(np.diag(c)) + 1e-6 * np.eye(d)
    return mu, np.linalg.inv(c)


def maha(x, g):
    d = x - g[0]
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", d, g[1], d), 0))


def fit_head(inside, outside, lam):
    """As guard::Outlier::fit: L2 logistic regression by Newton, standardised, each side half the weight."""
    return fit_head_groups(inside, [(outside, 1.0)], lam)


def fit_head_groups(inside, groups, lam):
    """The same with the outside half split between groups [(features, share)] by their shares
    (`calibrate --outliers` gives each folder the same share)."""
    mu, sd = inside.mean(0), inside.std(0) + 1e-6
    outside = np.concatenate([g for g, _ in groups])
    total = sum(s for _, s in groups)
    X = np.concatenate([outside, inside])
    y = np.r_[np.ones(len(outside)), np.zeros(len(inside))]
    wt = np.r_[np.concatenate([np.full(len(g), 0.5 * s / total / len(g)) for g, s in groups]),
               np.full(len(inside), 0.5 / len(inside))]
    Z = np.c_[(X - mu) / sd, np.ones(len(X))]
    R = lam * np.eye(Z.shape[1])
    R[-1, -1] = 0
    w = np.zeros(Z.shape[1])
    for _ in range(50):
        p = 1 / (1 + np.exp(-Z @ w))
        step = np.linalg.solve((Z * (wt * p * (1 - p))[:, None]).T @ Z + R, Z.T @ (wt * (p - y)) + R @ w)
        w -= step
        if np.abs(step).max() < 1e-9:
            break
    return lambda x: np.c_[(x - mu) / sd, np.ones(len(x))] @ w


def thresholds(val, dist, head, refuse=0.01):
    """Each test at a share s of every folder, s lowered in twentieths until the union is within refuse."""
    s = refuse
    while True:
        dt = max(np.quantile(dist(v), 1 - s, method="higher") for v in val)
        ht = max(np.quantile(head(v), 1 - s, method="higher") for v in val) if head else np.inf
        out = lambda x: (dist(x) > dt) | ((head(x) > ht) if head else False)
        if s <= 0 or max(out(v).mean() for v in val) <= refuse + 1e-12:
            return out
        s = max(s - refuse / 20, 0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--fit", nargs="+", required=True)
    ap.add_argument("--max-fit", type=int, default=1200)
    ap.add_argument("--val", nargs="+", required=True)
    ap.add_argument("--test", nargs="+", required=True)
    ap.add_argument("--train-ood", nargs="+", required=True)
    ap.add_argument("--ood", nargs="+", required=True)
    ap.add_argument("--lambda", dest="lams", type=float, nargs="+", default=[0.01])
    ap.add_argument("--real-ood", nargs="*", default=[])
    ap.add_argument("--aerial", nargs="*", default=[])
    ap.add_argument("--grid", default="1x1", help="ROWSxCOLS: pool the full-size taps per cell too (1x1: the engine's features)")
    a = ap.parse_args()
    GRID[0] = tuple(int(v) for v in a.grid.split("x"))
    torch.set_num_threads(2)
    m = load_model(a.model)
    feats = lambda paths: guard_features(m, paths)
    inside = np.concatenate([feats(frames_of(d)[:a.max_fit]) for d in a.fit])
    val = [feats(frames_of(d)) for d in a.val]
    test = {os.path.basename(d.rstrip("/")): feats(frames_of(d)) for d in a.test}
    train_ood = {k: feats(v) for d in a.train_ood for k, v in frames_of(d).items()}
    ood = {k: feats(v) for d in a.ood for k, v in frames_of(d).items()}
    real, colourless = {}, {}
    for d in a.real_ood:
        for k, v in frames_of(d).items():
            if k in real:  # a second folder's kind of the same name: named by its folder
                k = f"{os.path.basename(d.rstrip('/'))}:{k}"
            real[k] = feats(v)
            colourless[k] = np.array([CHROMA[p] < 1.0 for p in v])
    aerial_paths = [sorted(os.path.join(d, f) for f in os.listdir(d) if f.endswith(".png")) for d in a.aerial]
    if any(not p for p in aerial_paths):
        sys.exit("--aerial: a folder holds no .png frame")
    aerial = np.concatenate([feats(p) for p in aerial_paths]) if aerial_paths else None
    g = fit_gaussian(inside)
    dist = lambda x: maha(x, g)

    def show_real(name, out, kinds):
        acc = {k: int((~out(real[k]) & ~colourless[k]).sum()) for k in kinds}
        refused = f"; real aerial refused {int(out(aerial).sum())} of {len(aerial)}" if aerial is not None else ""
        print(f"{name:34s} real accepted {sum(acc.values())} of {sum(len(real[k]) for k in kinds)}: "
              + " ".join(f"{k} {v}/{len(real[k])}" for k, v in acc.items()) + refused, flush=True)

    def show(name, out, kinds):
        tests = " ".join(f"{k} {100 * out(x).mean():.1f} %" for k, x in test.items())
        acc = {k: int((~out(ood[k])).sum()) for k in kinds}
        print(f"{name:34s} test refused: {tests}; accepted {sum(acc.values())} of {sum(len(ood[k]) for k in kinds)}: "
              + " ".join(f"{k} {v}" for k, v in acc.items()), flush=True)

    show("distance alone", thresholds(val, dist, None), list(ood))
    if real:
        show_real("distance alone", thresholds(val, dist, None), list(real))
    for lam in a.lams:
        head = fit_head(inside, np.concatenate(list(train_ood.values())), lam)
        show(f"distance + head, lambda {lam}", thresholds(val, dist, head), list(ood))
        if real:
            show_real(f"distance + head, lambda {lam}", thresholds(val, dist, head), list(real))
            everything = np.concatenate(list(train_ood.values()) + list(real.values()))
            head = fit_head(inside, everything, lam)
            out = thresholds(val, dist, head)
            show(f"  + every real kind, lambda {lam}", out, list(ood))
            show_real(f"  + every real kind (fitted on)", out, list(real))
            for left in real:
                head = fit_head(inside, np.concatenate(list(train_ood.values()) + [v for k, v in real.items() if k != left]), lam)
                show_real(f"  + real kinds but {left}", thresholds(val, dist, head), [left])
        for left in train_ood:
            if left not in ood:
                continue
            head = fit_head(inside, np.concatenate([v for k, v in train_ood.items() if k != left]), lam)
            show(f"  fitted without {left}", thresholds(val, dist, head), [left])


if __name__ == "__main__":
    main()
