#!/usr/bin/env python3
"""Does fitting the guard's outlier head on real photographs (beside the made-here pictures)
teach it to refuse real photographs it never saw? Measured in PyTorch on the engine's guard
features (outlier_head.guard_features), leaving one real set out of the fit at a time.

    V/bin/python tools/guard/head_real.py --model weights/small-hvo.safetensors \\
        --fit v2-train v1-train --max-fit 1200 --val v2-val v2-val3 v1-val --test v2-test v1-test \\
        --train-ood ood-train --ood ood --real real-nonaerial real-nonaerial-2 real-nonaerial-3 ... \\
        --aerial real-aerial real-aerial-3 [--lambda 0.01] [--real-share 0.5] [--cache DIR] \
        [--real-test DIR... [--heads linear mlp]]

The head is the engine's (an L2 logistic regression over standardised features, inside and
outside each weighted to half), with the outside half split between groups: the made-here
pictures (--train-ood) and the real sets in the fit, each real set weighing as much as the
others together times --real-share / number of real sets. For each real set left out: its
pictures accepted (colourless ones count as refused, as the engine refuses them), the other
real sets' (fitted on), the real aerial frames refused (which it must take), the made-here seed-7
pictures accepted and the share of test frames refused, thresholds set as `calibrate` does.
With --real-test, the --real sets are all fitted on and the --real-test sets only measured, with
the engine's linear head and/or a one-hidden-layer one (`mlp`: does a nonlinear head separate what
the linear one cannot? Measured 2026-12-25: barely, docs/BENCHMARKS.md).
"""
import argparse
import hashlib
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import outlier_head as oh  # noqa: E402
from measure import frames_of, load_model  # noqa: E402


def fit_mlp(inside, groups, lam, hidden=64, epochs=300, seed=0):
    """A one-hidden-layer head over the same standardised features, the same weights per group,
    weight decay lam, full-batch Adam: does a nonlinear head separate what the linear one cannot?"""
    mu, sd = inside.mean(0), inside.std(0) + 1e-6
    outside = np.concatenate([g for g, _ in groups])
    total = sum(s for _, s in groups)
    X = torch.tensor((np.concatenate([outside, inside]) - mu) / sd, dtype=torch.float32)
    y = torch.tensor(np.r_[np.ones(len(outside)), np.zeros(len(inside))], dtype=torch.float32)
    wt = torch.tensor(np.r_[np.concatenate([np.full(len(g), 0.5 * s / total / len(g)) for g, s in groups]),
                            np.full(len(inside), 0.5 / len(inside))], dtype=torch.float32)
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, 1))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=lam)
    for _ in range(epochs):
        opt.zero_grad()
        loss = (wt * torch.nn.functional.binary_cross_entropy_with_logits(net(X)[:, 0], y, reduction="none")).sum()
        loss.backward()
        opt.step()

    def head(x):
        with torch.no_grad():
            return net(torch.tensor((x - mu) / sd, dtype=torch.float32))[:, 0].double().numpy()
    return head


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--fit", nargs="+", required=True)
    ap.add_argument("--max-fit", type=int, default=1200)
    ap.add_argument("--val", nargs="+", required=True)
    ap.add_argument("--test", nargs="+", required=True)
    ap.add_argument("--train-ood", nargs="+", required=True)
    ap.add_argument("--ood", nargs="+", default=[])
    ap.add_argument("--real", nargs="+", required=True, help="real non-aerial folders (ood.json), one group each")
    ap.add_argument("--aerial", nargs="+", required=True, help="real aerial folders (.png), which must be taken")
    ap.add_argument("--lambda", dest="lams", type=float, nargs="+", default=[0.01])
    ap.add_argument("--real-share", type=float, nargs="+", default=[0.5])
    ap.add_argument("--cache", default="target/guard-features")
    ap.add_argument("--real-test", nargs="*", default=[], help="real non-aerial folders never fitted on (measured only)")
    ap.add_argument("--heads", nargs="+", default=["linear"], help="linear and/or mlp")
    a = ap.parse_args()
    torch.set_num_threads(2)
    m = load_model(a.model)
    tag = hashlib.sha1(open(a.model, "rb").read()).hexdigest()[:10]

    def feats(name, paths):
        """Features of paths, cached per model and folder; colourless flags beside."""
        path = os.path.join(a.cache, tag, name.strip("/").replace("/", "_") + ".npz")
        if os.path.exists(path):
            z = np.load(path)
            if len(z["f"]) == len(paths):
                return z["f"], z["c"]
        f = oh.guard_features(m, paths)
        c = np.array([oh.CHROMA[p] < 1.0 for p in paths])
        os.makedirs(os.path.dirname(path), exist_ok=True)
        np.savez(path, f=f, c=c)
        return f, c

    def kinds(d):
        return {k: feats(f"{d}:{k}", v) for k, v in frames_of(d).items()}

    def pngs(d):
        return sorted(os.path.join(d, f) for f in os.listdir(d) if f.endswith(".png"))

    def fit_frames(d):
        """The first frames of a training set; from rgb/ while a ranged set is still being written."""
        if os.path.exists(os.path.join(d, "dataset.json")):
            return frames_of(d)[:a.max_fit]
        return sorted(os.path.join(d, "rgb", f) for f in os.listdir(os.path.join(d, "rgb")))[:a.max_fit]

    inside = np.concatenate([feats(f"{d}@{a.max_fit}", fit_frames(d))[0] for d in a.fit])
    val = [feats(d, frames_of(d))[0] for d in a.val]
    test = {os.path.basename(d.rstrip("/")): feats(d, frames_of(d))[0] for d in a.test}
    train_ood = np.concatenate([f for d in a.train_ood for f, _ in kinds(d).values()])
    ood = np.concatenate([f for d in a.ood for f, _ in kinds(d).values()]) if a.ood else None
    real = {}
    for d in a.real + a.real_test:
        ks = kinds(d)
        real[os.path.basename(d.rstrip("/"))] = (np.concatenate([f for f, _ in ks.values()]), np.concatenate([c for _, c in ks.values()]),
                                                  [k for k, (f, _) in ks.items() for _ in range(len(f))])
    aerial = {os.path.basename(d.rstrip("/")): feats(d, pngs(d))[0] for d in a.aerial}
    g = oh.fit_gaussian(inside)
    dist = lambda x: oh.maha(x, g)

    def report(name, out, sets):
        tests = " ".join(f"{k} {100 * out(x).mean():.1f}%" for k, x in test.items())
        acc = []
        for s in sets:
            f, c, ks = real[s]
            taken = ~out(f) & ~c
            per = {}
            for k, t in zip(ks, taken):
                per[k] = per.get(k, 0) + int(t)
            acc.append(f"{s} {int(taken.sum())}/{len(f)} ({' '.join(f'{k} {v}' for k, v in per.items())})")
        aer = " ".join(f"{k} {int(out(x).sum())}/{len(x)}" for k, x in aerial.items())
        made = f"; made-here seed 7 accepted {int((~out(ood)).sum())}/{len(ood)}" if ood is not None else ""
        print(f"{name:40s} test refused {tests}; real accepted: {'; '.join(acc)}; real aerial refused {aer}{made}", flush=True)

    report("distance alone", oh.thresholds(val, dist, None), list(real))
    for lam in a.lams:
        head = oh.fit_head(inside, train_ood, lam)
        report(f"head on made-here only, lambda {lam}", oh.thresholds(val, dist, head), list(real))
        for share in a.real_share:
            if a.real_test:  # the --real sets fitted on, the --real-test sets measured
                fitted = [os.path.basename(d.rstrip("/")) for d in a.real]
                held = [os.path.basename(d.rstrip("/")) for d in a.real_test]
                groups = [(train_ood, 1.0)] + [(real[k][0][~real[k][1]], share / len(fitted)) for k in fitted]
                for kind in a.heads:
                    h = oh.fit_head_groups(inside, groups, lam) if kind == "linear" else fit_mlp(inside, groups, lam)
                    out = oh.thresholds(val, dist, h)
                    report(f"{kind} lambda {lam} share {share}: held out", out, held)
                    report(f"   ... the sets fitted on", out, fitted)
                continue
            for left in real:
                fitted = [k for k in real if k != left]
                # colour pictures only: the colourless test refuses the grey ones whatever the head says
                groups = [(train_ood, 1.0)] + [(real[k][0][~real[k][1]], share / len(fitted)) for k in fitted]
                out = oh.thresholds(val, dist, oh.fit_head_groups(inside, groups, lam))
                report(f"lambda {lam} share {share}, left out {left}", out, [left])
                report(f"   ... the sets fitted on", out, fitted)


if __name__ == "__main__":
    main()
