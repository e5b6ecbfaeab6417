#!/usr/bin/env python3
"""Pictures that are not aerial views, for measuring the out-of-domain guard (issue 25): none of them
is a photograph we will be judged on; they are what can be made here without data.

    V/bin/python tools/guard/make_ood.py --out target/ood --per-kind 40 [--corrupt SYNTH_DIR]

Kinds (each --per-kind pictures, 240x320 PNG, seeded, one folder per kind):
  noise      uniform, Gaussian and salt-and-pepper noise, and smooth random fields at random scales
  texture    stripes, checkerboards, rings, plaid and random blobs in random palettes
  grid       puzzles and documents: a sudoku-like grid with digits, text lines, a spreadsheet
  indoor     a room in perspective: floor, walls, ceiling, a window, furniture boxes
  portrait   a face-like close-up: a large skin-toned oval, eyes, nose, mouth, hair, a plain background
  still      a still life: fruit-like discs with highlights in a bowl on a table, a wall behind
  painting   brush strokes and colour fields, as an abstract painting
  corrupted  (with --corrupt) synth frames destroyed beyond use: blackout, whiteout, heavy blur,
             heavy noise, inverted colours, one colour channel, a frame rotated upside down and mirrored
Also writes `ood.json`: the kinds and their files.
"""
import argparse
import json
import math
import os
import random

import numpy as np
from PIL import Image, ImageDraw, ImageFilter

H, W = 240, 320


def palette(rng, n):
    return [tuple(rng.randint(0, 255) for _ in range(3)) for _ in range(n)]


def noise(rng):
    kind = rng.randrange(4)
    nrng = np.random.default_rng(rng.randrange(1 << 30))
    if kind == 0:
        a = nrng.integers(0, 256, (H, W, 3))
    elif kind == 1:
        a = np.clip(nrng.normal(rng.uniform(60, 200), rng.uniform(20, 80), (H, W, 3)), 0, 255)
    elif kind == 2:
        a = np.full((H, W, 3), rng.randint(0, 255))
        m = nrng.random((H, W))
        a[m < 0.1] = 0
        a[m > 0.9] = 255
    else:
        s = rng.choice([4, 8, 16, 32])
        small = nrng.random((H // s + 2, W // s + 2, 3)) * 255
        a = np.asarray(Image.fromarray(small.astype(np.uint8)).resize((W + 2 * s, H + 2 * s), Image.BICUBIC))[s:s + H, s:s + W]
    return Image.fromarray(np.asarray(a, dtype=np.uint8))


def texture(rng):
    img = Image.new("RGB", (W, H), palette(rng, 1)[0])
    d = ImageDraw.Draw(img)
    cols = palette(rng, 4)
    kind = rng.randrange(5)
    step = rng.randint(6, 40)
    if kind == 0:
        for i in range(-H, W + H, step):
            d.line([(i, 0), (i + rng.randint(-H, H), H)], fill=rng.choice(cols), width=step // 2)
    elif kind == 1:
        for y in range(0, H, step):
            for x in range(0, W, step):
                if (x // step + y // step) % 2:
                    d.rectangle([x, y, x + step, y + step], fill=cols[0])
    elif kind == 2:
        cx, cy = rng.randint(0, W), rng.randint(0, H)
        for r in range(400, 0, -step):
            d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=cols[(r // step) % 4])
    elif kind == 3:
        for y in range(0, H, step):
            d.rectangle([0, y, W, y + step // 3], fill=cols[1])
        for x in range(0, W, step):
            d.rectangle([x, 0, x + step // 3, H], fill=cols[2])
    else:
        for _ in range(rng.randint(20, 120)):
            x, y, r = rng.randint(0, W), rng.randint(0, H), rng.randint(3, 40)
            d.ellipse([x - r, y - r, x + r, y + r], fill=rng.choice(cols))
    return img


def grid(rng):
    paper = tuple(rng.randint(200, 255) for _ in range(3))
    img = Image.new("RGB", (W, H), paper)
    d = ImageDraw.Draw(img)
    ink = tuple(rng.randint(0, 60) for _ in range(3))
    kind = rng.randrange(3)
    if kind == 0:  # a sudoku
        s = rng.randint(20, 26)
        x0, y0 = (W - 9 * s) // 2, (H - 9 * s) // 2
        for i in range(10):
            wdt = 3 if i % 3 == 0 else 1
            d.line([(x0 + i * s, y0), (x0 + i * s, y0 + 9 * s)], fill=ink, width=wdt)
            d.line([(x0, y0 + i * s), (x0 + 9 * s, y0 + i * s)], fill=ink, width=wdt)
        for r in range(9):
            for c in range(9):
                if rng.random() < 0.4:
                    d.text((x0 + c * s + s // 3, y0 + r * s + s // 5), str(rng.randint(1, 9)), fill=ink)
    elif kind == 1:  # a page of text
        for y in range(10, H - 10, rng.randint(9, 14)):
            x = 10
            while x < W - 30:
                word = "".join(rng.choice("abcdefghijklmnopqrstuvwxyz") for _ in range(rng.randint(2, 9)))
                d.text((x, y), word, fill=ink)
                x += 7 * len(word) + 6
    else:  # a spreadsheet
        cw, rh = rng.randint(40, 70), rng.randint(14, 20)
        for x in range(0, W, cw):
            d.line([(x, 0), (x, H)], fill=(150, 150, 150))
        for y in range(0, H, rh):
            d.line([(0, y), (W, y)], fill=(150, 150, 150))
            for x in range(0, W, cw):
                d.text((x + 3, y + 2), f"{rng.randint(0, 99999)}", fill=ink)
    return img


def indoor(rng):
    img = Image.new("RGB", (W, H))
    d = ImageDraw.Draw(img)
    wall, floor, ceil = palette(rng, 3)
    vx, vy = rng.randint(120, 200), rng.randint(90, 150)
    bx0, by0, bx1, by1 = vx - rng.randint(40, 90), vy - rng.randint(30, 60), vx + rng.randint(40, 90), vy + rng.randint(30, 60)
    d.polygon([(0, H), (W, H), (bx1, by1), (bx0, by1)], fill=floor)
    d.polygon([(0, 0), (W, 0), (bx1, by0), (bx0, by0)], fill=ceil)
    d.polygon([(0, 0), (bx0, by0), (bx0, by1), (0, H)], fill=tuple(int(c * 0.8) for c in wall))
    d.polygon([(W, 0), (bx1, by0), (bx1, by1), (W, H)], fill=tuple(int(c * 0.9) for c in wall))
    d.rectangle([bx0, by0, bx1, by1], fill=wall)
    if rng.random() < 0.7:
        d.rectangle([bx0 + 10, by0 + 8, bx0 + 40, by0 + 30], fill=(200, 220, 255))
    for _ in range(rng.randint(1, 4)):
        x, y = rng.randint(20, W - 80), rng.randint(by1, H - 30)
        fw, fh = rng.randint(30, 90), rng.randint(20, 60)
        c = palette(rng, 1)[0]
        d.rectangle([x, y - fh, x + fw, y], fill=c)
        d.polygon([(x, y - fh), (x + 12, y - fh - 10), (x + fw + 12, y - fh - 10), (x + fw, y - fh)], fill=tuple(min(255, v + 30) for v in c))
    return img.filter(ImageFilter.GaussianBlur(0.6))


def portrait(rng):
    img = Image.new("RGB", (W, H), palette(rng, 1)[0])
    d = ImageDraw.Draw(img)
    skin = rng.choice([(224, 172, 105), (198, 134, 66), (141, 85, 36), (255, 219, 172), (180, 140, 100), (120, 90, 60)])
    cx, cy, rx, ry = W // 2 + rng.randint(-30, 30), H // 2 + rng.randint(-10, 20), rng.randint(70, 110), rng.randint(90, 130)
    hair = palette(rng, 1)[0]
    d.ellipse([cx - rx - 10, cy - ry - 20, cx + rx + 10, cy + ry // 3], fill=hair)
    d.ellipse([cx - rx, cy - ry, cx + rx, cy + ry], fill=skin)
    for ex in (-1, 1):
        x = cx + ex * rx // 2.5
        d.ellipse([x - 14, cy - 25, x + 14, cy - 8], fill=(250, 250, 250))
        d.ellipse([x - 6, cy - 22, x + 6, cy - 10], fill=palette(rng, 1)[0])
    d.polygon([(cx, cy - 5), (cx - 10, cy + 25), (cx + 10, cy + 25)], fill=tuple(int(c * 0.85) for c in skin))
    d.chord([cx - 35, cy + 30, cx + 35, cy + 60], 0, 180, fill=(150, 40, 50))
    return img.filter(ImageFilter.GaussianBlur(1.0))


def still(rng):
    img = Image.new("RGB", (W, H), palette(rng, 1)[0])
    d = ImageDraw.Draw(img)
    table_y = rng.randint(130, 180)
    d.rectangle([0, table_y, W, H], fill=palette(rng, 1)[0])
    bx, bw = rng.randint(60, 120), rng.randint(140, 200)
    for _ in range(rng.randint(4, 9)):
        r = rng.randint(15, 35)
        x, y = rng.randint(bx, bx + bw), rng.randint(table_y - 60, table_y)
        c = rng.choice([(200, 30, 30), (240, 200, 40), (60, 160, 40), (250, 140, 20), (120, 30, 120)])
        d.ellipse([x - r, y - r, x + r, y + r], fill=c)
        d.ellipse([x - r // 2, y - r // 2, x - r // 5, y - r // 5], fill=(255, 255, 230))
    d.chord([bx - 20, table_y - 40, bx + bw + 20, table_y + 40], 0, 180, fill=palette(rng, 1)[0])
    return img.filter(ImageFilter.GaussianBlur(0.8))


def painting(rng):
    img = Image.new("RGB", (W, H), palette(rng, 1)[0])
    d = ImageDraw.Draw(img)
    cols = palette(rng, 6)
    for _ in range(rng.randint(3, 8)):
        x0, y0 = rng.randint(-50, W), rng.randint(-50, H)
        d.rectangle([x0, y0, x0 + rng.randint(40, 200), y0 + rng.randint(40, 200)], fill=rng.choice(cols))
    for _ in range(rng.randint(30, 150)):
        x, y = rng.randint(0, W), rng.randint(0, H)
        a, ln = rng.uniform(0, math.pi), rng.randint(10, 80)
        d.line([(x, y), (x + ln * math.cos(a), y + ln * math.sin(a))], fill=rng.choice(cols), width=rng.randint(2, 12))
    return img.filter(ImageFilter.GaussianBlur(rng.uniform(0.5, 2.0)))


def corrupted(rng, frames):
    img = Image.open(rng.choice(frames)).convert("RGB").resize((W, H))
    a = np.asarray(img).astype(np.float32)
    kind = rng.randrange(7)
    nrng = np.random.default_rng(rng.randrange(1 << 30))
    if kind == 0:
        a = a * rng.uniform(0.0, 0.08)
    elif kind == 1:
        a = 255 - (255 - a) * rng.uniform(0.0, 0.08)
    elif kind == 2:
        a = np.asarray(img.filter(ImageFilter.GaussianBlur(rng.uniform(12, 30)))).astype(np.float32)
    elif kind == 3:
        a = a + nrng.normal(0, rng.uniform(90, 160), a.shape)
    elif kind == 4:
        a = 255 - a
    elif kind == 5:
        c = rng.randrange(3)
        a[..., [k for k in range(3) if k != c]] = 0
    else:
        a = a[::-1, ::-1]
    return Image.fromarray(np.clip(a, 0, 255).astype(np.uint8))


KINDS = {"noise": noise, "texture": texture, "grid": grid, "indoor": indoor, "portrait": portrait, "still": still, "painting": painting}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--per-kind", type=int, default=40)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--corrupt", help="a synth dataset whose rgb/ frames to corrupt (kind 'corrupted')")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    kinds = dict(KINDS)
    if a.corrupt:
        frames = sorted(os.path.join(a.corrupt, "rgb", f) for f in os.listdir(os.path.join(a.corrupt, "rgb")))
        kinds["corrupted"] = lambda r: corrupted(r, frames)
    listing = {}
    for kind, make in kinds.items():
        os.makedirs(os.path.join(a.out, kind), exist_ok=True)
        listing[kind] = []
        for i in range(a.per_kind):
            name = f"{kind}/{kind}_{i:03d}.png"
            make(rng).save(os.path.join(a.out, name))
            listing[kind].append(name)
    with open(os.path.join(a.out, "ood.json"), "w") as f:
        json.dump({"generator": "tools/guard/make_ood.py", "seed": a.seed, "kinds": listing}, f, indent=1)
    print(f"wrote {sum(len(v) for v in listing.values())} pictures of {len(listing)} kinds to {a.out}")


if __name__ == "__main__":
    main()
