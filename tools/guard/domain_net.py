#!/usr/bin/env python3
"""An experiment: does a net trained for the question itself (is this an aerial view?) tell real
photographs from aerial frames where the segmentation nets' pooled features do not?

The Small architecture (the same as the shipped models, Cout 2, so the engine would run it as it
runs the hazard model), initialised from an HVO model but for its last conv, trained as a dense
classifier: every pixel of a synth frame is labelled aerial, every pixel of a picture that is not
an aerial view not aerial. A frame's score is the mean over its pixels of logit(not) - logit(aerial),
thresholded as the guard is: at most 1 % of each validation folder refused.

    V/bin/python tools/guard/domain_net.py --init weights/small-hvo.safetensors \\
        --pos v2-train v1-train --neg ood-train real-nonaerial-4 --val v2-val v1-val \\
        --test v2-test v1-test --held real-nonaerial real-nonaerial-2 real-nonaerial-3 \\
        --aerial real-aerial real-aerial-3 --made ood --minutes 30 [--out domain.pth]

Prints, after every --eval-every steps: the test frames refused, the held-out real pictures
accepted (colour ones: the engine refuses grey ones anyway), the real aerial frames refused (which
it must take) and the made-here seed-7 pictures accepted.

Measured (2026-12-25, one thread beside other work, init the shipped HVO model, lr 1e-4, batches
of 4 frames and 4 pictures): after 600 steps (20 min) it accepted 30 of the 51 held-out colour
real pictures at 1.7 % of v2 test refused (50 of 51 at the start), every real aerial frame, and
132 of the 320 made-here ones: learning, slowly; stopped for the outlier-exposure run of
tools/train/outliers.py, which teaches the guard's own features instead and needs nothing new in
the engine.
"""
import argparse
import os
import random
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from safetensors.torch import load_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "train"))
sys.path.insert(0, os.path.join(HERE, "..", "..", "tests", "fixtures"))
from augment import augment  # noqa: E402
from chroma import chroma_of  # noqa: E402
from make_golden import Small  # noqa: E402
from measure import frames_of  # noqa: E402


def pictures(d):
    f = frames_of(d)
    if isinstance(f, dict):
        return [p for v in f.values() for p in v]
    return f


def pngs(d):
    return sorted(os.path.join(d, f) for f in os.listdir(d) if f.endswith(".png"))


def read(paths):
    return np.stack([np.asarray(Image.open(p).convert("RGB").resize((320, 240)), dtype=np.uint8) for p in paths])


def scores(m, rgb, batch=16):
    out = []
    with torch.no_grad():
        for i in range(0, len(rgb), batch):
            y = m(torch.from_numpy(rgb[i:i + batch].astype(np.float32) / 255))  # NHWC in and out
            out.append((y[..., 1] - y[..., 0]).mean((1, 2)).numpy())
    return np.concatenate(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--init", required=True)
    ap.add_argument("--pos", nargs="+", required=True)
    ap.add_argument("--max-pos", type=int, default=2000)
    ap.add_argument("--neg", nargs="+", required=True)
    ap.add_argument("--val", nargs="+", required=True)
    ap.add_argument("--test", nargs="+", required=True)
    ap.add_argument("--held", nargs="+", required=True)
    ap.add_argument("--aerial", nargs="+", required=True)
    ap.add_argument("--made", nargs="*", default=[])
    ap.add_argument("--minutes", type=float, default=30)
    ap.add_argument("--eval-every", type=int, default=300)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = random.Random(0)
    sd = {k: v.float() for k, v in load_file(a.init).items() if not k.startswith("finalConv")}
    m = Small(3, 2)
    m.load_state_dict(sd, strict=False)
    pos = [p for d in a.pos for p in pictures(d)[:a.max_pos]]
    neg_groups = []
    for d in a.neg:
        ps = [p for p in pictures(d) if chroma_of(np.asarray(Image.open(p).convert("RGB"))) >= 1.0]
        neg_groups.append(ps)
    print(f"{len(pos)} aerial frames, negatives: " + ", ".join(f"{len(g)} of {d}" for g, d in zip(neg_groups, a.neg)), flush=True)
    val = [read(pictures(d)) for d in a.val]
    test = {os.path.basename(d.rstrip("/")): read(pictures(d)) for d in a.test}
    held = {}
    for d in a.held:
        ps = [p for p in pictures(d) if chroma_of(np.asarray(Image.open(p).convert("RGB").resize((320, 240)))) >= 1.0]
        held[os.path.basename(d.rstrip("/"))] = (read(ps), ps)
    aerial = {os.path.basename(d.rstrip("/")): read(pngs(d)) for d in a.aerial}
    made = np.concatenate([read(pictures(d)) for d in a.made]) if a.made else None

    def evaluate(step):
        m.eval()
        t = max(np.quantile(scores(m, v), 0.99, method="higher") for v in val)
        tests = " ".join(f"{k} {100 * (scores(m, x) > t).mean():.1f}%" for k, x in test.items())
        acc = []
        for k, (x, ps) in held.items():
            s = scores(m, x)
            acc.append(f"{k} {int((s <= t).sum())}/{len(s)}")
            taken = [os.path.basename(p) for p, v in zip(ps, s) if v <= t]
            if taken:
                acc[-1] += " (" + " ".join(taken[:12]) + ")"
        aer = " ".join(f"{k} {int((scores(m, x) > t).sum())}/{len(x)}" for k, x in aerial.items())
        md = f"; made-here accepted {int((scores(m, made) <= t).sum())}/{len(made)}" if made is not None else ""
        print(f"step {step} ({(time.time() - began) / 60:.1f} min): threshold {t:.3f}; test refused {tests}; "
              f"held-out real accepted: {'; '.join(acc)}; real aerial refused {aer}{md}", flush=True)
        m.train()

    opt = torch.optim.Adam(m.parameters(), lr=a.lr)
    began = time.time()
    step = 0
    evaluate(0)
    m.train()
    while time.time() - began < a.minutes * 60:
        ps = rng.sample(pos, 4) + [rng.choice(g) for g in neg_groups for _ in range(4 // len(neg_groups) or 1)]
        labels = [0] * 4 + [1] * (len(ps) - 4)
        x = torch.from_numpy(read(ps).astype(np.float32) / 255)
        y = torch.tensor(labels, dtype=torch.int64)[:, None, None].expand(-1, 240, 320).contiguous()
        x, y = augment(x, y, rng.randrange(1 << 30))
        loss = F.cross_entropy(m(x).permute(0, 3, 1, 2), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step % a.eval_every == 0:
            print(f"  loss {loss.item():.4f}", flush=True)
            evaluate(step)
    evaluate(step)
    if a.out:
        torch.save(m.state_dict(), a.out)


if __name__ == "__main__":
    main()
