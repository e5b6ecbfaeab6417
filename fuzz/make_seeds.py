"""Seed corpora for the fuzz targets: small, valid-format inputs that reach deep into each parser.
Run once (torch and pillow from PyPI) from the repository root:

    V/bin/python fuzz/make_seeds.py

Writes fuzz/seeds/<target>/*. The fuzzer's own finds go to fuzz/corpus/<target>/ (cmin'd and
committed after a long run, see fuzz/README.md).
"""
import io, json, os, struct
import torch
from PIL import Image

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "seeds")


def put(target, name, data):
    d = os.path.join(ROOT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def safetensors(tensors, meta):
    header, blobs, off = {"__metadata__": meta} if meta is not None else {}, [], 0
    for name, (dtype, shape, data) in tensors.items():
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [off, off + len(data)]}
        blobs.append(data)
        off += len(data)
    h = json.dumps(header).encode()
    return struct.pack("<Q", len(h)) + h + b"".join(blobs)


META = {"safeuav.format_version": "1", "safeuav.arch": "small", "safeuav.in_channels": "3", "safeuav.out_channels": "3",
        "safeuav.task": "hvo", "safeuav.inputs": "rgb", "safeuav.color_order": "rgb", "safeuav.normalize": "div255"}
f32 = lambda n, v=0.5: struct.pack(f"<{n}f", *([v] * n))

# model_loader: our metadata with the first tensors of Small (wrong counts, shapes, dtypes, values).
put("model_loader", "meta_only", safetensors({}, META))
put("model_loader", "one_tensor", safetensors({"down1.weight": ("F32", [16, 3, 3, 3], f32(432))}, META))
put("model_loader", "bad_shape", safetensors({"down1.weight": ("F32", [16, 4, 3, 3], f32(576)), "down1.bias": ("F16", [16], b"\0" * 32)}, META))
put("model_loader", "nan", safetensors({"down1.bias": ("F32", [16], f32(16, float("nan")))}, META))
put("model_loader", "depth", safetensors({"up1.bias": ("F32", [1], f32(1))}, dict(META, **{"safeuav.task": "depth", "safeuav.out_channels": "1", "safeuav.depth_scale": "323.485"})))
put("model_loader", "large", safetensors({"downBlock1.conv1.weight": ("BF16", [1], b"\0\0")}, dict(META, **{"safeuav.arch": "large"})))
put("model_loader", "no_meta", safetensors({"x": ("I32", [2], b"\0" * 8)}, None))

# checkpoint: tiny PyTorch files in every layout the importer knows, and safetensors.

def landing_seeds():
    """Random bytes (fixed seed): the landing body reads every field from a byte stream, so any
    bytes are a valid input; a small first byte picks a small map (see bodies::landing)."""
    import random
    r = random.Random(11)
    for i in range(12):
        n = r.choice([64, 300, 1200, 4000, 9000])
        data = bytearray(r.getrandbits(8) for _ in range(n))
        if i % 4 != 3:
            data[0] = 1 + i % 7
        put("landing", "seed%02d" % i, bytes(data))


def save(obj, legacy=False):
    b = io.BytesIO()
    torch.save(obj, b, _use_new_zipfile_serialization=not legacy)
    return b.getvalue()

small = {"down1.weight": torch.zeros(16, 3, 3, 3, dtype=torch.float16), "down1.bias": torch.ones(16)}
put("checkpoint", "state_dict.pth", save({"state_dict": {"module." + k: v for k, v in small.items()}, "epoch": 3}))
put("checkpoint", "legacy.pkl", save({"weights": list(small.values()), "optimizer": {"lr": 0.1}}, legacy=True))
put("checkpoint", "named.pkl", save({"weights": small, "history_dict": {}, "model_state": None}))
put("checkpoint", "strided.pth", save({"w": torch.zeros(4, 4).t(), "e": torch.zeros(1).expand(64), "i": torch.arange(6)}))
put("checkpoint", "safetensors", safetensors({"finalConv.weight": ("F32", [3, 16, 1, 1], f32(48)), "weights.0": ("F64", [1], b"\0" * 8)}, {"safeuav.task": "hvo"}))

# image: small PNGs and JPEGs (baseline, progressive, grey, palette, alpha), one byte of mode first.
def img(mode, size, fmt, **kw):
    im = Image.new(mode, size)
    im.putdata([tuple((x * 37 + y) % 256 for y in range(len(mode))) if len(mode) > 1 else (x * 37) % 256 for x in range(size[0] * size[1])])
    b = io.BytesIO()
    im.save(b, fmt, **kw)
    return b.getvalue()

for i, (name, data) in enumerate([
    ("rgb.png", img("RGB", (24, 16), "PNG")),
    ("rgba.png", img("RGBA", (7, 5), "PNG")),
    ("grey.png", img("L", (9, 9), "PNG")),
    ("palette.png", img("P", (8, 8), "PNG")),
    ("baseline.jpg", img("RGB", (24, 16), "JPEG", quality=80)),
    ("progressive.jpg", img("RGB", (33, 17), "JPEG", progressive=True)),
    ("grey.jpg", img("L", (16, 16), "JPEG")),
]):
    put("image", name, bytes([i]) + data)

# capi: a few call sequences (the bytes pick config, calls and their arguments).
for i, seq in enumerate([b"\0" * 40, bytes(range(64)), b"\x02\x01\x10\x00\x00\x00" + b"\x00" * 30 + b"\x05", b"\x03" * 48, b"\xff" * 64]):
    put("capi", f"seq{i}", seq)

# landing: random byte streams (see landing_seeds).
landing_seeds()
print("seeds in", ROOT)
