#!/usr/bin/env bash
# The shipped models of world v2, end to end, as they were made (run by hand: hours on 2 cores;
# CI never runs it). Each step writes into $OUT; the last ones replace weights/ and its logs.
#
#   bash tools/train/world_v2.sh [STEP...]      steps: data hvo hazard depth rgbd convert calibrate eval
#
# Environment: OUT (default target/v2), PY (default V/bin/python), HOURS (per training run's
# limit, default 2). Datasets: world v2 train 6,000 (seed 1), val 300 (seed 1), test 300 (seed 2,
# held out), and world v1 train 2,000 (seed 1, mixed in: the old world is part of the task).
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-target/v2}
DATA=${DATA:-$OUT/data}
PY=${PY:-V/bin/python}
HOURS=${HOURS:-2.5}
BIN=target/release/safeuav
mkdir -p "$OUT" "$DATA"
steps=("$@")
[ ${#steps[@]} -gt 0 ] || steps=(data hvo hazard depth rgbd convert calibrate eval)
has() { local s; for s in "${steps[@]}"; do [ "$s" = "$1" ] && return 0; done; return 1; }
train() { nice -n 5 "$PY" tools/train/train.py --arch small --threads 2 --max-hours "$HOURS" "$@"; }

if has data; then
    cargo build --release --locked
    $BIN synth --out "$DATA/v2-val" --count 300 --split val --seed 1
    # More validation frames for the guard's threshold and the temperature (a 1 % quantile of 300
    # frames is their third-highest score).
    $BIN synth --out "$DATA/v2-val3" --count 700 --split val --seed 3
    $BIN synth --out "$DATA/v2-test" --count 300 --split test --seed 2
    $BIN synth --out "$DATA/v2-train" --count 6000 --split train --seed 1
    # Pictures that are not aerial views: seed 7 (corrupting world v1 test frames; and ground-level
    # views, seed 17) are measured;
    # seed 11, corrupting training frames, is what calibrate's outlier head is fitted against.
    "$PY" tools/guard/make_ood.py --out "$DATA/ood" --per-kind 40 --seed 7 --corrupt "$DATA/v1-test"
    "$PY" tools/guard/make_ood.py --out "$DATA/ood-train" --per-kind 100 --seed 11 --corrupt "$DATA/v2-train"
    cargo run --release --locked --example ood_views -- "$DATA/ood-street" 40 17
    $BIN synth --generator v1 --out "$DATA/v1-train" --count 2000 --split train --seed 1
    $BIN synth --generator v1 --out "$DATA/v1-val" --count 100 --split val --seed 1
    $BIN synth --generator v1 --out "$DATA/v1-test" --count 200 --split test --seed 2
fi
TRAIN=("$DATA/v2-train" "$DATA/v1-train")
if has hvo; then
    # One epoch of all 8,000 frames from the world v1 net (2026-12-17), then the shipped third run
    # (2026-12-18): epochs of 2,000 fresh frames on a cosine over 1.45 h of wall time, V weighted
    # 1.5 (an obstacle read as ground is the costly error), best validation mIoU (epoch 14 of 15).
    train --data "${TRAIN[@]}" --val "$DATA/v2-val" --task hvo --init weights/small-hvo.safetensors --epochs 1 --lr 5e-4 \
        --out "$OUT/small-hvo1.pth" --log "$OUT/small-hvo1.log.json" --meta "$OUT/small-hvo1.meta.json"
    train --data "${TRAIN[@]}" --val "$DATA/v2-val" --task hvo --init "$OUT/small-hvo1.pth" --epochs 100 --epoch-frames 2000 \
        --max-hours 1.45 --schedule time --lr 3e-4 --crop 176x240 --class-weights 1,1.5,1 \
        --out "$OUT/small-hvo.pth" --log "$OUT/small-hvo.log.json" --meta "$OUT/small-hvo.meta.json"
fi
if has hazard; then
    # Semantic labels exist in world v2 only; initialised from the HVO net (features transfer).
    # The shipped one: 1 epoch of 3,000 frames at 5e-4, then 6 of 2,000 at 3e-4 (best mIoU: 5),
    # then 1.42 h on a time cosine from 2e-4 with water weighted 1.5, best validation water IoU kept,
    # then the fourth and fifth runs below.
    train --data "$DATA/v2-train" --val "$DATA/v2-val" --task hazard --init "$OUT/small-hvo1.pth" --epochs 1 --epoch-frames 3000 --lr 5e-4 \
        --crop 176x240 --out "$OUT/small-hazard1.pth" --log "$OUT/small-hazard1.log.json" --meta "$OUT/small-hazard1.meta.json"
    train --data "$DATA/v2-train" --val "$DATA/v2-val" --task hazard --init "$OUT/small-hazard1.pth" --epochs 6 --epoch-frames 2000 --lr 3e-4 \
        --crop 176x240 --out "$OUT/small-hazard2.pth" --log "$OUT/small-hazard2.log.json" --meta "$OUT/small-hazard2.meta.json"
    train --data "$DATA/v2-train" --val "$DATA/v2-val" --task hazard --init "$OUT/small-hazard2.pth" --epochs 100 --epoch-frames 2000 \
        --max-hours 1.42 --schedule time --lr 2e-4 --crop 176x240 --class-weights 1,1.5,1 --select-class 1 \
        --out "$OUT/small-hazard3.pth" --log "$OUT/small-hazard3.log.json" --meta "$OUT/small-hazard3.meta.json"
    # Fourth run: water weighted 3 from lr 1.5e-4, best validation water IoU kept (one thread beside
    # other work, stopped by hand after epoch 5 of the 1.05 h).
    train --data "$DATA/v2-train" --val "$DATA/v2-val" --task hazard --init "$OUT/small-hazard3.pth" --epochs 100 --epoch-frames 2000 \
        --max-hours 1.05 --schedule time --lr 1.5e-4 --crop 176x240 --class-weights 1,3,1 --select-class 1 \
        --out "$OUT/small-hazard4.pth" --log "$OUT/small-hazard4.log.json" --meta "$OUT/small-hazard4.meta.json"
    # Fifth run: the same from lr 1e-4 over 1.55 h (one thread; stopped by hand after epoch 15,
    # best epoch 14 kept).
    train --data "$DATA/v2-train" --val "$DATA/v2-val" --task hazard --init "$OUT/small-hazard4.pth" --epochs 100 --epoch-frames 2000 \
        --max-hours 1.55 --schedule time --lr 1e-4 --crop 176x240 --class-weights 1,3,1 --select-class 1 \
        --out "$OUT/small-hazard5.pth" --log "$OUT/small-hazard5.log.json" --meta "$OUT/small-hazard5.meta.json"
    # Sixth run (shipped): the same from lr 5e-5 over 1.75 h, seed 1 (one thread; stopped by hand in
    # epoch 18 at 1.73 h, best epoch 11 kept).
    train --data "$DATA/v2-train" --val "$DATA/v2-val" --task hazard --init "$OUT/small-hazard5.pth" --epochs 100 --epoch-frames 2000 \
        --max-hours 1.75 --schedule time --lr 5e-5 --seed 1 --crop 176x240 --class-weights 1,3,1 --select-class 1 \
        --out "$OUT/small-hazard.pth" --log "$OUT/small-hazard.log.json" --meta "$OUT/small-hazard.meta.json"
fi
if has depth; then
    train --data "${TRAIN[@]}" --val "$DATA/v2-val" --task depth --depth-factor 500 --init weights/small-depth.safetensors --epochs 3 --lr 3e-4 --crop 176x240 \
        --out "$OUT/small-depth.pth" --log "$OUT/small-depth.log.json" --meta "$OUT/small-depth.meta.json"
fi
if has rgbd; then
    train --data "${TRAIN[@]}" --val "$DATA/v2-val" --task rgbd-hvo --depth-factor 500 --init weights/small-rgbd-hvo.safetensors --epochs 2 --lr 5e-4 --crop 176x240 \
        --out "$OUT/small-rgbd-hvo.pth" --log "$OUT/small-rgbd-hvo.log.json" --meta "$OUT/small-rgbd-hvo.meta.json"
fi
if has convert; then
    $BIN convert "$OUT/small-hvo.pth" -o "$OUT/small-hvo.safetensors" --arch small --task hvo --dtype f16 --meta-json "$OUT/small-hvo.meta.json"
    $BIN convert "$OUT/small-hazard.pth" -o "$OUT/small-hazard.safetensors" --arch small --task hazard --dtype f16 --meta-json "$OUT/small-hazard.meta.json"
    $BIN convert "$OUT/small-depth.pth" -o "$OUT/small-depth.safetensors" --arch small --task depth --depth-scale 500 --dtype f16 --meta-json "$OUT/small-depth.meta.json"
    $BIN convert "$OUT/small-rgbd-hvo.pth" -o "$OUT/small-rgbd-hvo.safetensors" --arch small --task hvo --in-channels 4 --inputs rgb,depth --dtype f16 \
        --meta-json "$OUT/small-rgbd-hvo.meta.json"
fi
if has calibrate; then
    # Temperature (least ECE) and guard on the validation splits of every world a model was
    # trained on (a guard fitted on v2 alone refuses v1 frames), each folder refusing at most 1 %
    # (0.5 % refused 0.7 % of world v2 test but let 88 % of noise pictures through: the 1 % it is,
    # docs/BENCHMARKS.md); the guard's Gaussian on 1,200 training frames each, and the outlier
    # head of the landing models (HVO, hazard) against the seed-11 non-aerial pictures.
    $BIN calibrate --model "$OUT/small-hvo.safetensors" --data "$DATA/v2-val" "$DATA/v2-val3" "$DATA/v1-val" --fit "$DATA/v2-train" "$DATA/v1-train" \
        --max-fit 1200 --outliers "$DATA/ood-train" --backend cpu -o "$OUT/small-hvo.cal.safetensors"
    $BIN calibrate --model "$OUT/small-depth.safetensors" --data "$DATA/v2-val" "$DATA/v2-val3" "$DATA/v1-val" --fit "$DATA/v2-train" "$DATA/v1-train" \
        --max-fit 1200 --backend cpu -o "$OUT/small-depth.cal.safetensors"
    # The hazard net: world v2 only (world v1 has no semantic labels).
    $BIN calibrate --model "$OUT/small-hazard.safetensors" --data "$DATA/v2-val" "$DATA/v2-val3" --fit "$DATA/v2-train" --max-fit 1200 \
        --outliers "$DATA/ood-train" --backend cpu -o "$OUT/small-hazard.cal.safetensors"
fi
if has eval; then
    L=$OUT/logs
    mkdir -p "$L"
    $BIN eval --model "$OUT/small-hvo.cal.safetensors" --data "$DATA/v2-test" --backend cpu --reliability "$L/reliability-hvo.png" --json "$L/eval-hvo-v2.json"
    $BIN eval --model "$OUT/small-hvo.cal.safetensors" --data "$DATA/v1-test" --backend cpu --json "$L/eval-hvo-v1.json"
    $BIN eval --model "$OUT/small-hvo.cal.safetensors" --data "$DATA/v2-test" --backend cpu --corrupt all --json "$L/eval-hvo-corrupt.json"
    $BIN eval --model "$OUT/small-hazard.cal.safetensors" --data "$DATA/v2-test" --backend cpu --json "$L/eval-hazard-v2.json"
    $BIN eval --model "$OUT/small-hazard.cal.safetensors" --data "$DATA/v2-test" --backend cpu --corrupt all --json "$L/eval-hazard-corrupt.json"
    $BIN eval --model "$OUT/small-depth.cal.safetensors" --data "$DATA/v2-test" --backend cpu --json "$L/eval-depth-v2.json"
    $BIN eval --model "$OUT/small-depth.cal.safetensors" --stage2 "$OUT/small-rgbd-hvo.safetensors" --data "$DATA/v2-test" --backend cpu --json "$L/eval-two-stage-v2.json"
    $BIN eval --landing --model "$OUT/small-hvo.cal.safetensors" --data "$DATA/v2-test" --backend cpu --semantic --reliability "$L/site-confidence.png" --json "$L/eval-landing-v2.json"
    $BIN eval --landing --model "$OUT/small-hvo.cal.safetensors" --hazard-model "$OUT/small-hazard.cal.safetensors" --data "$DATA/v2-test" --backend cpu --semantic \
        --json "$L/eval-landing-v2-hazard.json"
    $BIN eval --model "$OUT/small-hvo.cal.safetensors" --data "$DATA/v2-test" --ood "$DATA/ood" --ood "$DATA/ood-street" --backend cpu --json "$L/eval-guard.json"
fi
