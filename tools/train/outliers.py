"""Outlier exposure for train.py (--outliers): teach a Small net's own guard features to tell its
training frames from pictures that are not aerial views.

Why: the engine's out-of-domain guard pools three of the net's tensors (the first conv's output,
the bottleneck, the last decoder block: per channel the mean, the deviation and its logarithm,
src/guard.rs) and `safeuav calibrate` fits a linear head on them. On the shipped models' features a
real photograph of a face or an animal is near a world-v2 frame in every direction a head can find
(docs/GUARD.md). Here a linear head over exactly those features is trained with the net, beside
its segmentation loss, so that the features come to hold the difference; `calibrate` then fits its
own head on the trained features as on any model. Nothing in the engine changes.

Each step draws --outlier-batch pictures (the --outliers folders in turn, colour pictures only:
the engine refuses grey ones anyway), augments them as the frames, and adds weight x the head's
logistic loss (the batch's frames labelled in, the pictures out, each side half the weight).
"""
import json
import os
import random
import sys

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "guard"))
from measure import taps  # noqa: E402,F401  (the forward pass keeping the guard's taps; train.py uses it)


def pooled(y1, s, u1):
    """The guard's features (Small: each tensor's channels are its groups): [N, 480]."""
    out = []
    for t in (y1, s, u1):
        sd = t.std((2, 3), unbiased=False)
        out += [t.mean((2, 3)), sd, torch.log(sd + 1e-3)]
    return torch.cat(out, 1)


class Exposure:
    def __init__(self, folders, size, batch, weight, seed):
        self.batch, self.weight = batch, weight
        self.rng = random.Random(seed)
        self.groups = []
        h, w = size
        for d in folders:
            with open(os.path.join(d, "ood.json")) as f:
                kinds = json.load(f)["kinds"]
            pics = []
            for rel in (p for v in kinds.values() for p in v):
                rgb = np.asarray(Image.open(os.path.join(d, rel)).convert("RGB").resize((w, h)), dtype=np.uint8)
                chroma = (rgb.max(-1).astype(np.int16) - rgb.min(-1)).mean()
                if chroma >= 1.0 and rgb.mean(-1).std() >= 1.0:
                    pics.append(rgb)
            if not pics:
                raise SystemExit(f"--outliers {d}: no colour picture with contrast")
            self.groups.append(torch.from_numpy(np.stack(pics)))
        self.head = None

    def describe(self):
        return ", ".join(f"{len(g)}" for g in self.groups)

    def start(self, model, frames, device):
        """The head, and the features' standardisation from the initial net on `frames` (uint8 [N, H, W, 3])."""
        with torch.no_grad():
            f = torch.cat([pooled(*taps(model, (frames[i:i + 8].float() / 255).permute(0, 3, 1, 2).to(device))[:3])
                           for i in range(0, len(frames), 8)])
        self.mu, self.sd = f.mean(0), f.std(0) + 1e-3
        self.head = torch.nn.Linear(f.shape[1], 1).to(device)
        return list(self.head.parameters())

    def draw(self):
        """--outlier-batch pictures, the folders in turn: uint8 [k, H, W, 3]."""
        return torch.stack([self.groups[i % len(self.groups)][self.rng.randrange(len(self.groups[i % len(self.groups)]))]
                            for i in range(self.batch)])

    def loss(self, y1, s, u1, frames):
        """The head's weighted logistic loss: the first `frames` images in, the rest out."""
        z = self.head((pooled(y1, s, u1) - self.mu) / self.sd)[:, 0]
        n = len(z) - frames
        target = torch.cat([torch.zeros(frames), torch.ones(n)]).to(z.device)
        per = F.binary_cross_entropy_with_logits(z, target, reduction="none")
        return self.weight * 0.5 * (per[:frames].mean() + per[frames:].mean())
