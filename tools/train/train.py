#!/usr/bin/env python3
"""Trains a SafeUAV net on a `safeuav synth` dataset and exports a PyTorch state_dict that
`safeuav convert` turns into a model file (the same path a user's own checkpoint takes).

The nets are the reference definitions the golden fixtures use (tests/fixtures/make_golden.py), not a
copy. Losses are the paper's: L2 on depth divided by a stated factor F (so targets are in [0, ~1];
--depth-loss l1 for the median), cross-entropy on HVO. The two-stage second net (RGB + depth -> HVO) is trained on the ground-truth depth
divided by F as its fourth channel: what a first-stage depth model outputs in its own units; or, with
--stage1 MODEL, on that depth model's own outputs (what `--stage2` feeds it at inference).

    V/bin/python tools/train/train.py --data TRAIN_DIR --val VAL_DIR --arch small --task hvo \\
        --epochs 10 --out target/small-hvo.pth --log target/small-hvo.log.json
    cargo run --release -- convert target/small-hvo.pth -o weights/small-hvo.safetensors --arch small --task hvo --dtype f16

Tasks: depth (RGB -> depth), hvo (RGB -> HVO), rgbd-hvo (RGB + depth/F -> HVO), hazard (RGB -> other /
water / avoid, from world v2's semantic labels: NOLAND_CLASSES). Prints one line per epoch (train loss,
validation loss and metric) and writes them to --log as JSON.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "fixtures"))
from make_golden import Large, Small  # noqa: E402  (one definition of the nets)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from augment import augment  # noqa: E402
from outliers import Exposure, taps  # noqa: E402  (taps: tools/guard/measure.py)
from lovasz import lovasz_softmax  # noqa: E402


# The hazard (no-land) model's classes (task "hazard"), from the semantic codes of `safeuav synth`
# (dataset.json "semantic_classes"): 0 other (nothing against landing on it), 1 water, 2 avoid
# (roads, rail, vehicles, people: surfaces where a landing endangers someone or the vehicle).
NOLAND_CLASSES = ["other", "water", "avoid"]
SEMANTIC_TO_NOLAND = {"water": 1, "road": 2, "rail": 2, "vehicle": 2, "person": 2}


def noland_map(info):
    """A lookup table semantic code -> no-land class for a dataset's `semantic_classes`."""
    names = info.get("semantic_classes")
    if not names:
        raise SystemExit("task hazard needs semantic labels: a world v2 dataset (dataset.json 'semantic_classes')")
    lut = np.zeros(256, dtype=np.int64)
    lut[:] = 255  # unknown codes are left out of the loss
    for code, name in enumerate(names):
        lut[code] = SEMANTIC_TO_NOLAND.get(name, 0)
    return lut


# What a hazard's pixels become in an HVO training target where the label says H (task hvo and
# rgbd-hvo, world v2 frames): people, vehicles and poles (semantic "other") and facades V, trees
# and bushes O. Set by --hazard-labels.
HAZARD_TARGETS = {"person": 1, "vehicle": 1, "other": 1, "facade": 1, "vegetation": 2}
HAZARD_LABELS = [True]


def hazard_targets(info):
    """semantic code -> HVO class for a hazard's pixels (-1: keep the label), or None without semantics."""
    names = info.get("semantic_classes")
    if not names:
        return None
    lut = np.full(256, -1, dtype=np.int64)
    for code, name in enumerate(names):
        lut[code] = HAZARD_TARGETS.get(name, -1)
    return lut


def load(folders, task, factor, truth_depth=True):
    """(RGB uint8 [N, H, W, 3], extra input float16 [N, H, W, 1] or None, targets) of one or more
    dataset folders in the synth layout. RGB stays uint8 (10,000 frames of 240x320 fit in 2.3 GB)
    and becomes float in [0, 1] per batch (`as_input`); a second-stage depth channel is float16
    (none read with truth_depth False: --stage1 makes it); class targets are uint8 (255: left out
    of the loss), widened per batch (`widened`), which is an eighth of int64's 4.9 GB for 8,000 frames."""
    rgbs, extras, ys = [], [], []
    for folder in folders:
        with open(os.path.join(folder, "dataset.json")) as f:
            info = json.load(f)
        lut = noland_map(info) if task == "hazard" else None
        hazards = hazard_targets(info) if task in ("hvo", "rgbd-hvo") and HAZARD_LABELS[0] else None
        for name in info["frames"]:
            rgbs.append(np.asarray(Image.open(os.path.join(folder, "rgb", name + ".png")).convert("RGB"), dtype=np.uint8))
            if task == "depth" or (task == "rgbd-hvo" and truth_depth):
                depth = np.load(os.path.join(folder, "depth", name + ".npy")).astype(np.float32)
            if task == "depth":
                # Rays that meet nothing (NaN, world v1) stay NaN: the loss and metrics leave them
                # out. World v2 caps every depth (the sky's too) at its depth_cap.
                ys.append(depth[..., None] / factor)
            elif task == "hazard":
                ys.append(lut[np.asarray(Image.open(os.path.join(folder, "semantic", name + ".png")), dtype=np.uint8)].astype(np.uint8))
            else:
                hvo = np.asarray(Image.open(os.path.join(folder, "hvo", name + ".png")), dtype=np.int64)
                if hazards is not None:
                    # HVO is geometry and its 5x5 majority erases small things (most of a person's
                    # pixels come out H): a pixel of a hazard is never H in the training target.
                    sem = np.asarray(Image.open(os.path.join(folder, "semantic", name + ".png")), dtype=np.uint8)
                    hvo = np.where((hvo == 0) & (hazards[sem] >= 0), hazards[sem], hvo)
                ys.append(hvo.astype(np.uint8))
                if task == "rgbd-hvo" and truth_depth:
                    # As a second-stage input, no depth reads as far: F metres (1.0).
                    extras.append(np.nan_to_num(depth / factor, nan=1.0, posinf=1.0, neginf=1.0)[..., None].astype(np.float16))
    extra = torch.from_numpy(np.stack(extras)) if extras else None
    return torch.from_numpy(np.stack(rgbs)), extra, torch.from_numpy(np.stack(ys))


def stage1_outputs(path, rgb, batch=16):
    """A depth model's raw outputs (metres / F, float16 [N, H, W, 1]) on uint8 RGB frames: the
    second stage's fourth channel as the engine's two-stage pipeline feeds it."""
    model = Small(3, 1)
    model.load_state_dict(read_state(path))
    model.eval()
    outs = []
    with torch.no_grad():
        for i in range(0, len(rgb), batch):
            outs.append(model(as_input(rgb[i:i + batch], None)).to(torch.float16))
    return torch.cat(outs)


def read_state(path):
    """A state_dict (.pth), or a model file of the engine's (.safetensors: f16 widened)."""
    if path.endswith(".safetensors"):
        from safetensors.torch import load_file
        return {k: v.float() for k, v in load_file(path).items()}
    return torch.load(path, map_location="cpu")


def widened(y):
    """A batch of targets as the losses take them: class labels (uint8) as int64, depth as is."""
    return y.long() if y.dtype == torch.uint8 else y


def as_input(rgb, extra):
    """A batch as the net's float input: uint8 RGB to [0, 1], with the extra channel after it."""
    x = rgb.float() / 255.0
    return torch.cat([x, extra.float()], -1) if extra is not None else x


def loss_of(task, out, y, weights=None, lovasz=0.0, depth_loss="l2"):
    if task == "depth":
        known = torch.isfinite(y)
        # l2 is the paper's loss; l1's minimiser is the conditional median, the estimate that
        # minimises the mean absolute error the depth target is stated in, and its bounded
        # gradient keeps the sky (at the depth cap, twice the farthest ground) from ruling a step.
        fn = F.l1_loss if depth_loss == "l1" else F.mse_loss
        return fn(out[known], y[known])
    loss = F.cross_entropy(out.permute(0, 3, 1, 2), y, weight=weights, ignore_index=255)
    # Validation calls this without lovasz: its loss stays the plain cross-entropy of every run.
    return loss + lovasz * lovasz_softmax(out, y) if lovasz else loss


def evaluate(model, task, data, factor, batch):
    """Validation loss and metrics, in f32 (no autocast): depth mean absolute error in metres, or
    pixel accuracy and mIoU (one-vs-rest IoU averaged over the classes) for HVO and no-land."""
    x, extra, y = data
    model.eval()
    total, meters, n = 0.0, 0.0, 0
    classes = 3
    confusion = torch.zeros(classes, classes, dtype=torch.int64)
    with torch.no_grad():
        for i in range(0, len(x), batch):
            out = model(as_input(x[i:i + batch], None if extra is None else extra[i:i + batch]))
            yb = widened(y[i:i + batch])
            total += loss_of(task, out, yb).item() * len(yb)
            if task == "depth":
                known = torch.isfinite(yb)
                meters += (out[known] - yb[known]).abs().mean().item() * factor * len(yb)
            else:
                labelled = yb != 255
                t, p = yb[labelled], out.argmax(-1)[labelled]
                confusion += torch.bincount(t * classes + p, minlength=classes * classes).reshape(classes, classes)
            n += len(yb)
    model.train()
    if task == "depth":
        return {"val_loss": total / n, "val_meters": meters / n}
    tp = confusion.diag().double()
    iou = tp / (confusion.sum(0) + confusion.sum(1) - tp.long()).double().clamp(min=1)
    return {"val_loss": total / n, "val_pixel_accuracy": (tp.sum() / confusion.sum()).item(),
            "val_miou": iou.mean().item(), "val_iou": [round(v, 4) for v in iou.tolist()]}


def dataset_info(folders):
    """The provenance of one dataset folder, or a list of them for several."""
    def one(folder):
        with open(os.path.join(folder, "dataset.json")) as f:
            info = json.load(f)
        return {k: info[k] for k in ("generator", "seed", "split", "count", "height", "width") if k in info}
    return one(folders) if isinstance(folders, str) else (one(folders[0]) if len(folders) == 1 else [one(f) for f in folders])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, nargs="+", help="one or more training dataset folders")
    ap.add_argument("--val", required=True)
    ap.add_argument("--arch", choices=["small", "large"], default="small")
    ap.add_argument("--task", choices=["depth", "hvo", "rgbd-hvo", "hazard"], required=True)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--depth-factor", type=float, default=500.0, help="F: depth targets (and inputs) in metres / F")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="the .pth state_dict to write (best validation loss)")
    ap.add_argument("--log", help="per-epoch losses and metrics as JSON")
    ap.add_argument("--meta", help="provenance for `safeuav convert --meta-json`: datasets, command, best validation metrics")
    ap.add_argument("--amp", choices=["bf16", "off"], default="off",
                    help="bf16 autocast for the training steps (about 2x faster on CPUs with AVX512-BF16/AMX, 15x SLOWER "
                         "on CPUs without: an AMD EPYC with AVX2 only took 97.6 s against 6.4 s for the same epoch; "
                         "weights, optimizer and validation stay f32)")
    ap.add_argument("--flip", choices=["on", "off"], default="on",
                    help="random horizontal flips (the synth camera's heading is uniform, so a flipped frame is as likely)")
    ap.add_argument("--augment", choices=["on", "off"], default="on",
                    help="photometric and geometric augmentation (tools/train/augment.py; includes the flips)")
    ap.add_argument("--max-hours", type=float, default=0.0, help="stop after this many hours (0: no limit), keeping the best epoch")
    ap.add_argument("--schedule", choices=["epochs", "time"], default="epochs",
                    help="the cosine learning-rate decay runs over --epochs, or over --max-hours of wall time (so a run "
                         "cut by its time limit still ends at a low rate)")
    ap.add_argument("--select-class", type=int,
                    help="keep the epoch of the highest validation IoU of this class (e.g. 1: water for task hazard) "
                         "instead of mIoU")
    ap.add_argument("--epoch-frames", type=int, default=0,
                    help="frames per epoch, drawn afresh each epoch (0: all): shorter epochs, so --max-hours and the "
                         "best-epoch choice act more often on long sets")
    ap.add_argument("--crop", help="train on random HxW windows of each batch (e.g. 176x240: about half the pixels a step); "
                    "validation runs on whole frames")
    ap.add_argument("--hazard-labels", choices=["on", "off"], default="on",
                    help="HVO targets of world v2 frames: a hazard's pixels (people, vehicles, poles, facades, trees) never H")
    ap.add_argument("--class-weights", help="cross-entropy weight per class, e.g. 1,1.5,1 (HVO: V read H is the "
                    "costly error; validation loss stays unweighted)")
    ap.add_argument("--device", default="cpu", help="torch device, e.g. cuda for a GPU")
    ap.add_argument("--oversample", metavar="CLASS:FACTOR",
                    help="draw a training frame holding at least 0.5 %% of pixels of class CLASS FACTOR times as often "
                         "(e.g. 1:3 for water in task hazard: the frames whose water the model misses are a minority)")
    ap.add_argument("--init", help="start from this state_dict (.pth) instead of random weights (to train on)")
    ap.add_argument("--outliers", nargs="+", help="folders of pictures that are not aerial views (ood.json): outlier "
                    "exposure of the guard's features (tools/train/outliers.py; Small only)")
    ap.add_argument("--outlier-weight", type=float, default=0.5, help="weight of the outlier loss beside the task's")
    ap.add_argument("--outlier-batch", type=int, default=4, help="pictures drawn per step")
    ap.add_argument("--lovasz", type=float, default=0.0,
                    help="add this weight x the Lovász-softmax loss (a surrogate of 1 - IoU per class, "
                         "tools/train/lovasz.py) to the cross-entropy of a class task")
    ap.add_argument("--stage1", help="task rgbd-hvo: a depth model (.pth or .safetensors, Small) whose outputs, not the "
                    "ground truth, are the fourth channel (its depth scale must be --depth-factor)")
    ap.add_argument("--depth-loss", choices=["l2", "l1"], default="l2",
                    help="task depth: the paper's L2, or L1 (then the epoch of least validation metres is kept; "
                         "the logged val_loss stays L2)")
    ap.add_argument("--keep", choices=["best", "last"], default="best",
                    help="write the epoch of the best validation figure, or the last epoch (a run whose other loss, "
                         "e.g. --outliers, the validation figure does not see)")
    a = ap.parse_args()
    command = "python3 tools/train/train.py " + " ".join(sys.argv[1:])
    torch.set_num_threads(a.threads)
    HAZARD_LABELS[0] = a.hazard_labels == "on"
    torch.manual_seed(a.seed)
    x, extra, y = load(a.data, a.task, a.depth_factor, truth_depth=not a.stage1)
    val = load([a.val], a.task, a.depth_factor, truth_depth=not a.stage1)
    if a.stage1:
        if a.task != "rgbd-hvo":
            raise SystemExit(f"--stage1: the depth input of task rgbd-hvo, not task {a.task}")
        # The second stage learns from the depth it will be given, the first stage's, not the truth.
        extra, val = stage1_outputs(a.stage1, x), (val[0], stage1_outputs(a.stage1, val[0]), val[2])
        print(f"fourth channel: {a.stage1}'s outputs", flush=True)
    cin, cout = 3 + (0 if extra is None else extra.shape[-1]), (1 if a.task == "depth" else 3)
    model = (Large if a.arch == "large" else Small)(cin, cout).to(a.device)
    if a.init:
        state = read_state(a.init)
        first = state["down1.weight"]
        if first.shape[1] < cin:
            # An RGB net starting a second stage: the extra input channels begin with zero weight,
            # so training starts from exactly the RGB net's outputs and learns what depth adds.
            state["down1.weight"] = torch.cat([first, first.new_zeros(first.shape[0], cin - first.shape[1], *first.shape[2:])], 1)
            print(f"--init {a.init}: {first.shape[1]} input channels widened to {cin} (zero weights)", flush=True)
        model.load_state_dict(state)
    weights = None
    if a.class_weights:
        weights = torch.tensor([float(v) for v in a.class_weights.split(",")], device=a.device)
        if a.task == "depth" or len(weights) != cout or not bool((weights > 0).all()):
            raise SystemExit(f"--class-weights {a.class_weights}: expected {cout} positive numbers for task {a.task}")
    if a.lovasz and (a.task == "depth" or not a.lovasz > 0):
        raise SystemExit(f"--lovasz {a.lovasz}: expected a positive weight for a class task, not task {a.task}")
    amp_device = "cuda" if a.device.startswith("cuda") else "cpu"
    exposure, params = None, list(model.parameters())
    if a.outliers:
        if a.arch != "small":
            raise SystemExit("--outliers: the Small net only (its guard taps)")
        exposure = Exposure(a.outliers, tuple(x.shape[1:3]), a.outlier_batch, a.outlier_weight, a.seed)
        params += exposure.start(model, x[torch.randperm(len(x))[:256]], a.device)
        print(f"outlier exposure: {exposure.describe()} pictures, {a.outlier_batch} a step, weight {a.outlier_weight}", flush=True)
    opt = torch.optim.Adam(params, lr=a.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, a.epochs))
    # Depth keeps the epoch of least validation loss; classes the epoch of highest validation
    # mIoU (the metric the targets are in: with H at ~80 % of pixels the loss is dominated by H).
    key, sign = ("val_loss", 1.0) if a.task == "depth" else ("val_miou", -1.0)
    if a.task == "depth" and a.depth_loss == "l1":
        key = "val_meters"
    if a.select_class is not None:
        if a.task == "depth" or not 0 <= a.select_class < cout:
            raise SystemExit(f"--select-class {a.select_class}: expected a class in 0..{cout - 1} of a class task")
    if a.schedule == "time" and not a.max_hours:
        raise SystemExit("--schedule time needs --max-hours")
    log, best, best_entry, began = [], float("inf"), None, time.time()
    print(f"{a.arch} {a.task}: {len(x)} training / {len(val[0])} validation frames of {tuple(x.shape[1:3])}, Cin {cin}, "
          f"F {a.depth_factor}, augment {a.augment}", flush=True)
    step = 0
    crop = tuple(int(v) for v in a.crop.split("x")) if a.crop else None
    if crop and (crop[0] % 8 or crop[1] % 8 or crop[0] > x.shape[1] or crop[1] > x.shape[2]):
        raise SystemExit(f"--crop {a.crop}: expected HxW, multiples of 8 within the frames' {tuple(x.shape[1:3])}")
    draw = frame_weights(a, y, cout)
    for epoch in range(a.epochs):
        start, total, outlier_total = time.time(), 0.0, 0.0
        count = min(a.epoch_frames, len(x)) if a.epoch_frames else len(x)
        # Without --oversample every frame once in a random order; with it a weighted draw
        # without replacement (an epoch of fewer frames than the set favours the weighted ones).
        order = torch.randperm(len(x))[:count] if draw is None else torch.multinomial(draw, count, replacement=False)
        for i in range(0, len(order), a.batch):
            idx = order[i:i + a.batch]
            xb, yb = as_input(x[idx], None if extra is None else extra[idx]), widened(y[idx])
            frames = len(xb)
            if exposure:
                # The pictures ride along in the batch (their targets ignored) and are cropped
                # and augmented as the frames are.
                pictures = as_input(exposure.draw(), None)
                xb = torch.cat([xb, pictures])
                yb = torch.cat([yb, torch.full((len(pictures), *yb.shape[1:]), 255, dtype=yb.dtype)])
            if a.augment == "on":
                xb, yb = augment(xb, yb, a.seed * 1_000_003 + step)
            elif a.flip == "on" and torch.rand(()) < 0.5:
                xb, yb = xb.flip(2), yb.flip(2)
            if crop:
                # One random window of the batch: fewer pixels a step (the nets are fully
                # convolutional; they run on whole frames).
                ch, cw = crop
                top = int(torch.randint(0, xb.shape[1] - ch + 1, ()))
                left = int(torch.randint(0, xb.shape[2] - cw + 1, ()))
                xb, yb = xb[:, top:top + ch, left:left + cw], yb[:, top:top + ch, left:left + cw]
            step += 1
            if a.schedule == "time":
                done_share = min(1.0, (time.time() - began) / (a.max_hours * 3600))
                for g in opt.param_groups:
                    g["lr"] = a.lr * 0.5 * (1.0 + np.cos(np.pi * done_share))
            xb, yb = xb.to(a.device), yb.to(a.device)
            with torch.autocast(amp_device, dtype=torch.bfloat16, enabled=a.amp == "bf16"):
                if exposure:
                    y1, bottleneck, u1, logits = taps(model, xb.permute(0, 3, 1, 2))
                    out = logits.permute(0, 2, 3, 1)
                else:
                    out = model(xb)
            loss = loss_of(a.task, out.float()[:frames], yb[:frames], weights, a.lovasz, a.depth_loss)
            if exposure:
                extra_loss = exposure.loss(y1.float(), bottleneck.float(), u1.float(), frames)
                outlier_total += extra_loss.item() * frames
                loss = loss + extra_loss
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
            if step % 100 == 0:
                done = i + len(idx)
                rate = done / (time.time() - start)
                print(f"  epoch {epoch + 1}: {done}/{len(order)} frames, {rate:.2f} frames/s, loss {total / done:.4f}", flush=True)
        if a.schedule == "epochs":
            sched.step()
        entry = {"epoch": epoch + 1, "train_loss": total / len(order), **evaluate(model, a.task, val, a.depth_factor, a.batch),
                 "seconds": round(time.time() - start, 1)}
        if exposure:
            entry["train_outlier_loss"] = outlier_total / len(order)
        log.append(entry)
        print(json.dumps(entry), flush=True)
        score = -entry["val_iou"][a.select_class] if a.select_class is not None else sign * entry[key]
        if score < best or a.keep == "last":
            best, best_entry = min(score, best), entry
            torch.save({k: v.cpu() for k, v in model.state_dict().items()}, a.out + ".tmp")
            os.replace(a.out + ".tmp", a.out)
        # Log and provenance after every epoch, so a run stopped early still says what it made.
        write_records(a, command, log, best_entry, began)
        if a.max_hours and time.time() - began > a.max_hours * 3600:
            print(f"stopping after {epoch + 1} epochs: --max-hours {a.max_hours}", flush=True)
            break


def frame_weights(a, y, cout):
    """Per-frame draw weights for --oversample, or None: FACTOR for a frame with at least 0.5 % of
    its labelled pixels of the class, 1 for the rest."""
    if not a.oversample:
        return None
    try:
        cls, factor = a.oversample.split(":")
        cls, factor = int(cls), float(factor)
    except ValueError:
        raise SystemExit(f"--oversample {a.oversample}: expected CLASS:FACTOR, e.g. 1:3")
    if a.task == "depth" or not 0 <= cls < cout or not factor >= 1.0:
        raise SystemExit(f"--oversample {a.oversample}: expected a class in 0..{cout - 1} of a class task and a factor >= 1")
    share = ((y == cls).flatten(1).sum(1).double() / (y != 255).flatten(1).sum(1).clamp(min=1).double())
    holds = share >= 0.005
    print(f"--oversample: {int(holds.sum())} of {len(y)} frames hold class {cls}, drawn {factor} x as often", flush=True)
    return torch.where(holds, factor, 1.0).double()


def write_records(a, command, log, best_entry, began):
    if a.log:
        with open(a.log + ".tmp", "w") as f:
            json.dump({"args": vars(a), "command": command, "epochs": log}, f, indent=1)
        os.replace(a.log + ".tmp", a.log)
    if a.meta:
        meta = {"train.command": command, "train.dataset": json.dumps(dataset_info(a.data)),
                "train.validation_dataset": json.dumps(dataset_info(a.val)), "train.task": a.task,
                "train.depth_factor": str(a.depth_factor), "train.epochs": str(len(log)),
                "train.best_epoch": str(best_entry["epoch"]), "train.seconds": str(round(time.time() - began)),
                "train.torch": torch.__version__,
                "train.validation": json.dumps({k: v for k, v in best_entry.items() if k.startswith("val_")})}
        with open(a.meta + ".tmp", "w") as f:
            json.dump(meta, f, indent=1)
        os.replace(a.meta + ".tmp", a.meta)


if __name__ == "__main__":
    main()
