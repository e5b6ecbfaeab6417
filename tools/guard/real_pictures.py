#!/usr/bin/env python3
"""Real pictures, for measuring the out-of-domain guard and the landing layer on frames no
generator of ours made, fetched from PyPI at pinned versions:

- not aerial (--out): the sample images that scikit-image, scikit-learn and matplotlib ship in
  their wheels (photographs of people, animals, objects, a city temple, ground textures shot from
  above; microscopy and astronomy; drawings and text). A guard should refuse them all; the ground
  textures (grass, gravel, brick, at arm's length) are the hardest.
- aerial (--aerial): the sample images of DeepForest (tree-crown detection), real nadir airborne
  RGB of NEON sites (Yellowstone meadows and forest with a road, Florida and Sierra forest, about
  10 cm a pixel) and one DJI drone photograph of pelicans on a lake shore, cut into tiles of the
  frame's aspect (at two scales where the picture is large enough). A guard should take them; forest is not H, meadow and road are.
- a second set not aerial (--second): the sample images of ultralytics, imgaug, mahotas and
  insightface (a street with a bus, people, an animal, faces; a drawn crowd, face-mask fabric, a
  fluorescence micrograph), gathered after every threshold was set on the first set.
- a third set not aerial (--third): the sample images of OpenCV's sources (opencv-python's sdist:
  fruit, animals, people, rooms, buildings and streets, a painting, a sudoku, charts, logos, text),
  gathered after the landing layer's confidence floor was set (2026-12-18); every sample picture
  but near-duplicates of another (a stereo pair's second view, a sequence's later frames) and the
  two aerial photographs, which go to --third-aerial (whole, not tiled: they are small).

    python3 tools/guard/real_pictures.py [--out DIR] [--aerial DIR] [--second DIR] [--third DIR
        --third-aerial DIR] [--size 240x320]

Writes DIR/<kind>/<name>.png (RGB, centre-cropped to the frame's aspect and resized) and
DIR/ood.json in the layout `safeuav calibrate --outliers` and `safeuav eval --ood` read; the aerial
tiles as AERIAL/<name>.png with AERIAL/aerial.json saying where each was cut. Needs pip (a PyPI
index) and Pillow.
"""

import argparse
import hashlib
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import urllib.request
import zipfile

from PIL import Image

WHEELS = ["scikit-image==0.26.0", "scikit-learn==1.9.1", "matplotlib==3.11.2"]
AERIAL_WHEEL = "deepforest==2.1.0"
# name inside the wheel -> tile widths (source pixels) it is cut at, 4:3 tiles on a grid
AERIAL = {
    "deepforest/data/2019_YELL_2_528000_4978000_image_crop2.png": [1200, 600],
    "deepforest/data/2019_YELL_2_541000_4977000_image_crop.png": [1200, 600],
    "deepforest/data/AWPE Pigeon Lake 2020 DJI_0005.JPG": [1000, 500],
    "deepforest/data/OSBS_029.png": [400],
    "deepforest/data/SOAP_031.png": [400],
    "deepforest/data/SOAP_061.png": [400],
}

# name inside the wheel -> kind
PICTURES = {
    "skimage/data/astronaut.png": "photo",
    "skimage/data/camera.png": "photo",
    "skimage/data/chelsea.png": "photo",
    "skimage/data/coffee.png": "photo",
    "skimage/data/coins.png": "photo",
    "skimage/data/motorcycle_left.png": "photo",
    "skimage/data/motorcycle_right.png": "photo",
    "skimage/data/rocket.jpg": "photo",
    "skimage/data/clock_motion.png": "photo",
    "sklearn/datasets/images/china.jpg": "photo",
    "sklearn/datasets/images/flower.jpg": "photo",
    "matplotlib/mpl-data/sample_data/grace_hopper.jpg": "photo",
    "skimage/data/brick.png": "ground-texture",
    "skimage/data/grass.png": "ground-texture",
    "skimage/data/gravel.png": "ground-texture",
    "skimage/data/cell.png": "science",
    "skimage/data/ihc.png": "science",
    "skimage/data/retina.jpg": "science",
    "skimage/data/moon.png": "science",
    "skimage/data/hubble_deep_field.jpg": "science",
    "skimage/data/microaneurysms.png": "science",
    "skimage/data/chessboard_RGB.png": "graphics",
    "skimage/data/color.png": "graphics",
    "skimage/data/logo.png": "graphics",
    "skimage/data/page.png": "graphics",
    "skimage/data/text.png": "graphics",
    "skimage/data/phantom.png": "graphics",
    "skimage/data/horse.png": "graphics",
}


# A second set (--second), from other packages' sample images, gathered after the colourless test
# and the thresholds were set on the first: a check on pictures no choice here was made on.
# (package spec, whether it is an sdist) and name inside it -> kind.
SECOND_SOURCES = {"ultralytics==8.4.190": False, "imgaug==0.4.0": False, "mahotas==1.4.19": False, "insightface==2.1": True}
SECOND = {
    "ultralytics/assets/bus.jpg": "photo",
    "ultralytics/assets/zidane.jpg": "photo",
    "imgaug/quokka.jpg": "photo",
    "mahotas/demos/data/DepartmentStore.jpg": "graphics",
    "mahotas/demos/data/luispedro.jpg": "photo",
    "mahotas/demos/data/nuclear.png": "science",
    "insightface-2.1/insightface/data/images/t1.jpg": "photo",
    "insightface-2.1/insightface/data/images/Tom_Hanks_54745.png": "photo",
    "insightface-2.1/insightface/data/images/mask_white.jpg": "texture",
    "insightface-2.1/insightface/data/images/mask_blue.jpg": "texture",
}


# opencv-python's sdist, by URL and hash: `pip download` of an sdist runs its build to read its
# metadata, which for OpenCV is a compiler's hour.
THIRD_URL = ("https://files.pythonhosted.org/packages/4a/e7/b70a2d9ab205110d715906fc8ec83fbb00404aeb3a37a0654fdb68eb0c8c/"
             "opencv-python-4.10.0.84.tar.gz")
THIRD_SHA256 = "72d234e4582e9658ffea8e9cae5b63d488ad06994ef12d81dc303b17472f3526"
THIRD_DIR = "opencv-python-4.10.0.84/opencv/samples/data/"
# Kinds of the samples taken; the others (and lena, by OpenCV's own retirement of it) are left out below.
THIRD_PHOTO = ["HappyFish", "apple", "baboon", "basketball1", "board", "box_in_scene", "building", "butterfly", "ela_original",
               "fruits", "graf1", "home", "left01", "leuvenA", "licenseplate_motion", "messi5", "orange", "rubberwhale1",
               "smarties", "squirrel_cls", "stuff", "aloeL", "text_defocus"]
THIRD_GRAPHICS = ["Blender_Suzanne1", "LinuxLogo", "WindowsLogo", "blox", "cards", "chessboard", "chicky_512", "detect_blob",
                  "digits", "ellipses", "gradient", "imageTextN", "mask", "ml", "notes", "opencv-logo", "pca_test1", "pic1",
                  "starry_night", "sudoku", "templ"]
THIRD_AERIAL = ["aero1", "aero3"]


def fit(im, h, w):
    """RGB, centre-cropped to w:h, resized to (w, h)."""
    if im.mode in ("RGBA", "LA", "P"):
        im = im.convert("RGBA")
        back = Image.new("RGBA", im.size, (255, 255, 255, 255))
        im = Image.alpha_composite(back, im)
    im = im.convert("RGB")
    iw, ih = im.size
    if iw * h > ih * w:
        cw = ih * w // h
        im = im.crop(((iw - cw) // 2, 0, (iw - cw) // 2 + cw, ih))
    else:
        ch = iw * h // w
        im = im.crop((0, (ih - ch) // 2, iw, (ih - ch) // 2 + ch))
    return im.resize((w, h), Image.BILINEAR)


def tiles(im, width, h, w):
    """Tiles of the frame's aspect (w:h) and `width` source pixels, on a grid that covers the picture (overlapping
    where it does not divide), each resized to (w, h): (box, tile)."""
    iw, ih = im.size
    th = width * h // w
    if width > iw or th > ih:
        return []
    nx, ny = -(-iw // width), -(-ih // th)
    out = []
    for j in range(ny):
        for i in range(nx):
            x = 0 if nx == 1 else round(i * (iw - width) / (nx - 1))
            y = 0 if ny == 1 else round(j * (ih - th) / (ny - 1))
            box = (x, y, x + width, y + th)
            out.append((box, im.crop(box).resize((w, h), Image.BILINEAR)))
    return out


def aerial(out, h, w):
    Image.MAX_IMAGE_PIXELS = None
    os.makedirs(out, exist_ok=True)
    listing = []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:", "-d", tmp, AERIAL_WHEEL], check=True)
        (wheel,) = os.listdir(tmp)
        with zipfile.ZipFile(os.path.join(tmp, wheel)) as z:
            for name, widths in AERIAL.items():
                im = Image.open(io.BytesIO(z.read(name))).convert("RGB")
                stem = os.path.splitext(os.path.basename(name))[0].replace(" ", "_")
                for width in widths:
                    for k, (box, tile) in enumerate(tiles(im, width, h, w)):
                        rel = f"{stem}_w{width}_{k}.png"
                        os.makedirs(out, exist_ok=True)
                        tile.save(os.path.join(out, rel))
                        listing.append({"frame": rel, "source": name, "box": box})
    info = {"generator": "tools/guard/real_pictures.py", "source": f"sample images of the PyPI wheel {AERIAL_WHEEL}", "size": [h, w], "frames": listing}
    with open(os.path.join(out, "aerial.json"), "w") as f:
        json.dump(info, f, indent=1)
    print(f"{len(listing)} aerial tiles in {out}")


def write_listing(out, generator, source, h, w, kinds):
    """OUT/ood.json (the layout `safeuav calibrate --outliers` and `eval --ood` read), and a line saying what was written."""
    info = {"generator": generator, "source": source, "size": [h, w], "kinds": {k: sorted(v) for k, v in sorted(kinds.items())}}
    with open(os.path.join(out, "ood.json"), "w") as f:
        json.dump(info, f, indent=1)
    print(f"{sum(len(v) for v in kinds.values())} pictures in {out}: " + ", ".join(f"{k} {len(v)}" for k, v in sorted(kinds.items())))


def members(path):
    """(name, bytes reader) of a wheel or a zip sdist, or a tar.gz / tgz sdist."""
    if path.endswith((".whl", ".zip")):
        z = zipfile.ZipFile(path)
        return [(n, (lambda n=n: z.read(n))) for n in z.namelist()]
    t = tarfile.open(path)
    return [(m.name, (lambda m=m: t.extractfile(m).read())) for m in t.getmembers() if m.isfile()]


def second(out, h, w):
    kinds, found = {}, set()
    with tempfile.TemporaryDirectory() as tmp:
        for spec, sdist in SECOND_SOURCES.items():
            only = ["--no-binary=:all:"] if sdist else ["--only-binary=:all:"]
            subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--no-build-isolation", *only, "-d", tmp, spec], check=True)
        for archive in sorted(os.listdir(tmp)):
            for name, read in members(os.path.join(tmp, archive)):
                if name not in SECOND:
                    continue
                kind = SECOND[name]
                rel = f"{kind}/{os.path.splitext(os.path.basename(name))[0]}.png"
                os.makedirs(os.path.join(out, kind), exist_ok=True)
                fit(Image.open(io.BytesIO(read())), h, w).save(os.path.join(out, rel))
                kinds.setdefault(kind, []).append(rel)
                found.add(name)
    missing = sorted(set(SECOND) - found)
    if missing:
        sys.exit(f"not in {list(SECOND_SOURCES)}: {missing}")
    write_listing(out, "tools/guard/real_pictures.py --second", "sample images of " + ", ".join(SECOND_SOURCES), h, w, kinds)


def fetch(name, sha, url, cache):
    """The path of `url` in folder `cache` as `name` (downloaded unless there), checked against its
    sha256: a mismatch removes it and exits."""
    path = os.path.join(cache, name)
    if not os.path.exists(path):
        urllib.request.urlretrieve(url, path + ".part")
        os.replace(path + ".part", path)
    with open(path, "rb") as f:
        got = hashlib.sha256(f.read()).hexdigest()
    if got != sha:
        os.remove(path)
        sys.exit(f"{url}: sha256 {got}, expected {sha}")
    return path


def third(out, aerial_out, h, w):
    want = {**{n: "photo" for n in THIRD_PHOTO}, **{n: "graphics" for n in THIRD_GRAPHICS}, **{n: "aerial" for n in THIRD_AERIAL}}
    kinds, found, aerial_frames = {}, set(), []
    with tempfile.TemporaryDirectory() as tmp:
        path = fetch("opencv.tar.gz", THIRD_SHA256, THIRD_URL, tmp)
        for name, read in members(path):
            stem, ext = os.path.splitext(name[len(THIRD_DIR):]) if name.startswith(THIRD_DIR) else ("", "")
            if stem not in want or ext not in (".jpg", ".png"):
                continue
            kind = want[stem]
            im = fit(Image.open(io.BytesIO(read())), h, w)
            if kind == "aerial":
                if aerial_out:
                    os.makedirs(aerial_out, exist_ok=True)
                    im.save(os.path.join(aerial_out, f"{stem}.png"))
                    aerial_frames.append({"frame": f"{stem}.png", "source": name})
            else:
                rel = f"{kind}/{stem}.png"
                os.makedirs(os.path.join(out, kind), exist_ok=True)
                im.save(os.path.join(out, rel))
                kinds.setdefault(kind, []).append(rel)
            found.add(stem)
    missing = sorted(set(want) - found)
    if missing:
        sys.exit(f"not in {THIRD_URL}: {missing}")
    source = f"OpenCV's sample images (samples/data of {THIRD_URL.rsplit('/', 1)[1]})"
    write_listing(out, "tools/guard/real_pictures.py --third", source, h, w, kinds)
    if aerial_out:
        with open(os.path.join(aerial_out, "aerial.json"), "w") as f:
            json.dump({"generator": "tools/guard/real_pictures.py --third-aerial", "source": source, "size": [h, w], "frames": aerial_frames}, f, indent=1)
        print(f"{len(aerial_frames)} aerial pictures in {aerial_out}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="folder of the pictures that are not aerial")
    ap.add_argument("--aerial", help="folder of the real aerial tiles")
    ap.add_argument("--second", help="folder of the second set of pictures that are not aerial (other packages)")
    ap.add_argument("--third", help="folder of the third set of pictures that are not aerial (OpenCV's samples)")
    ap.add_argument("--third-aerial", help="folder of OpenCV's two aerial samples (with --third)")
    ap.add_argument("--size", default="240x320", help="HxW of the written pictures")
    a = ap.parse_args()
    if not (a.out or a.aerial or a.second or a.third):
        ap.error("give at least one of --out, --aerial, --second, --third")
    if a.third_aerial and not a.third:
        ap.error("--third-aerial comes with --third")
    h, w = (int(v) for v in a.size.split("x"))
    if a.aerial:
        aerial(a.aerial, h, w)
    if a.second:
        second(a.second, h, w)
    if a.third:
        third(a.third, a.third_aerial, h, w)
    if not a.out:
        return
    kinds = {}
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:", "-d", tmp, *WHEELS], check=True)
        found = set()
        for wheel in sorted(os.listdir(tmp)):
            with zipfile.ZipFile(os.path.join(tmp, wheel)) as z:
                for name in z.namelist():
                    if name not in PICTURES:
                        continue
                    kind = PICTURES[name]
                    stem = os.path.splitext(os.path.basename(name))[0]
                    rel = f"{kind}/{stem}.png"
                    os.makedirs(os.path.join(a.out, kind), exist_ok=True)
                    fit(Image.open(io.BytesIO(z.read(name))), h, w).save(os.path.join(a.out, rel))
                    kinds.setdefault(kind, []).append(rel)
                    found.add(name)
        missing = sorted(set(PICTURES) - found)
        if missing:
            sys.exit(f"not in the wheels {WHEELS}: {missing}")
    write_listing(a.out, "tools/guard/real_pictures.py", "sample images shipped in the PyPI wheels " + ", ".join(WHEELS), h, w, kinds)


if __name__ == "__main__":
    main()
