#!/usr/bin/env python3
"""Draws the synthetic aerial frames in this folder (numpy + pillow): fields, a road, roofs, trees.

    V/bin/pip install numpy pillow && V/bin/python examples/make_frames.py
"""
import numpy as np
from PIL import Image


def scene(h, w, seed):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    img = np.zeros((h, w, 3))
    img[:] = [0.32, 0.5, 0.22]  # grass
    img += 0.05 * np.sin(40 * x + 7 * y)[..., None]
    field = (x > 0.55) & (y < 0.45)
    img[field] = [0.72, 0.62, 0.35]  # a harvested field
    road = np.abs(y - (0.3 + 0.4 * x)) < 0.03
    img[road] = [0.42, 0.42, 0.44]
    for _ in range(6):  # roofs with a lit and a shaded side
        cy, cx, s = rng.uniform(0.35, 0.7), rng.uniform(0.05, 0.5), rng.uniform(0.05, 0.09)
        roof = (np.abs(y - cy) < s * 0.7) & (np.abs(x - cx) < s)
        img[roof & (x < cx)] = [0.62, 0.25, 0.2]
        img[roof & (x >= cx)] = [0.45, 0.17, 0.14]
    for _ in range(25):  # trees
        cy, cx, r = rng.uniform(0, 0.75), rng.uniform(0, 1), rng.uniform(0.01, 0.03)
        img[(y - cy) ** 2 + (x - cx) ** 2 < r * r] = [0.12, 0.28, 0.1]
    img += rng.normal(0, 0.02, img.shape)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


Image.fromarray(scene(240, 320, 1)).save("examples/frames/village.png")
Image.fromarray(scene(480, 640, 2)).save("examples/frames/farm.jpg", quality=90)
