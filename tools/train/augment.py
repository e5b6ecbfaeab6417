"""Photometric and geometric augmentation for training on `safeuav synth` frames, applied per batch
on the CPU in torch (train.py): what makes a net trained on renders hold on frames it has not seen.

Geometric (the same for inputs and targets): a random crop of 55-100 % of each side, resized back
to the frame size (bilinear for RGB and a depth input channel, nearest for labels and depth
targets: depth along the optical axis is unchanged by a crop, which narrows the field of view),
and horizontal flips. Photometric (inputs only, RGB channels): brightness, contrast, saturation,
per-channel gain (white balance) and gamma jitter; Gaussian blur; sensor noise; and JPEG at
quality 30-90 for a share of frames (PIL, in memory). Each is drawn per frame from documented
ranges, so one batch mixes clean and degraded frames.
"""
import io
import math
import random

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

# Chances and ranges (per frame).
P_CROP, CROP = 0.6, (0.55, 1.0)
P_FLIP = 0.5
P_COLOUR = 0.8
BRIGHTNESS, CONTRAST, SATURATION, GAIN, GAMMA = 0.25, 0.3, 0.4, 0.12, (0.7, 1.4)
P_BLUR, BLUR_SIGMA = 0.25, (0.4, 1.8)
P_NOISE, NOISE = 0.35, (0.005, 0.05)
P_JPEG, JPEG_QUALITY = 0.3, (30, 90)


def _resize(t, size, mode):
    """[N, H, W, C] float tensor resized to `size` (H, W)."""
    x = t.permute(0, 3, 1, 2)
    if mode == "nearest":
        x = F.interpolate(x, size=size, mode="nearest")
    else:
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
    return x.permute(0, 2, 3, 1)


def geometric(x, y, rng):
    """Crop-and-resize and flip each frame of a batch: x [N, H, W, C] float (inputs), y targets
    ([N, H, W] int64 classes or [N, H, W, 1] float depth). Returns new tensors."""
    n, h, w = x.shape[0], x.shape[1], x.shape[2]
    xs, ys = [], []
    for i in range(n):
        xi, yi = x[i:i + 1], y[i:i + 1]
        if rng.random() < P_CROP:
            s = rng.uniform(*CROP)
            ch, cw = max(8, int(round(h * s))), max(8, int(round(w * s * rng.uniform(0.9, 1.1))))
            cw = min(cw, w)
            top, left = rng.randint(0, h - ch), rng.randint(0, w - cw)
            xi = _resize(xi[:, top:top + ch, left:left + cw], (h, w), "bilinear")
            yc = yi[:, top:top + ch, left:left + cw]
            if yc.dtype == torch.int64:
                yi = _resize(yc[..., None].float(), (h, w), "nearest")[..., 0].long()
            else:
                yi = _resize(yc, (h, w), "nearest")
        if rng.random() < P_FLIP:
            xi, yi = xi.flip(2), yi.flip(2)
        xs.append(xi)
        ys.append(yi)
    return torch.cat(xs), torch.cat(ys)


def _gauss_kernel(sigma):
    r = max(1, int(math.ceil(2.5 * sigma)))
    k = torch.exp(-(torch.arange(-r, r + 1, dtype=torch.float32) ** 2) / (2 * sigma * sigma))
    return k / k.sum(), r


def photometric(x, rng):
    """Colour, blur, noise and JPEG on the RGB channels (the first three) of x [N, H, W, C] in
    [0, 1]; other channels (a depth input) are left as they are."""
    out = x.clone()
    for i in range(x.shape[0]):
        rgb = out[i, :, :, :3]
        if rng.random() < P_COLOUR:
            rgb = rgb * (1 + rng.uniform(-BRIGHTNESS, BRIGHTNESS))
            mean = rgb.mean()
            rgb = (rgb - mean) * (1 + rng.uniform(-CONTRAST, CONTRAST)) + mean
            grey = rgb.mean(-1, keepdim=True)
            rgb = (rgb - grey) * (1 + rng.uniform(-SATURATION, SATURATION)) + grey
            rgb = rgb * torch.tensor([1 + rng.uniform(-GAIN, GAIN) for _ in range(3)])
            rgb = rgb.clamp(0, 1) ** rng.uniform(*GAMMA)
        if rng.random() < P_BLUR:
            k, r = _gauss_kernel(rng.uniform(*BLUR_SIGMA))
            c = rgb.permute(2, 0, 1)[:, None]
            c = F.conv2d(F.pad(c, (r, r, 0, 0), mode="replicate"), k.view(1, 1, 1, -1))
            c = F.conv2d(F.pad(c, (0, 0, r, r), mode="replicate"), k.view(1, 1, -1, 1))
            rgb = c[:, 0].permute(1, 2, 0)
        if rng.random() < P_NOISE:
            rgb = rgb + torch.randn_like(rgb) * rng.uniform(*NOISE)
        rgb = rgb.clamp(0, 1)
        if rng.random() < P_JPEG:
            img = Image.fromarray((rgb.numpy() * 255).round().astype(np.uint8))
            buf = io.BytesIO()
            img.save(buf, format="JPEG", quality=rng.randint(*JPEG_QUALITY))
            rgb = torch.from_numpy(np.asarray(Image.open(buf).convert("RGB"), dtype=np.float32) / 255.0)
        out[i, :, :, :3] = rgb
    return out


def augment(x, y, seed):
    """Both, with a generator of `seed` (so a run is repeatable)."""
    rng = random.Random(seed)
    x, y = geometric(x, y, rng)
    return photometric(x, rng), y
