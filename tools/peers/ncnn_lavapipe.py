#!/usr/bin/env python3
"""safeuav's GPU engine against ncnn-Vulkan on the same Vulkan device, in one run (issue 13's
lavapipe target: Small <= 0.6x ncnn's median, Large <= 0.75x).

Both run the same seeded nets at 240x320, batch 1, f32: safeuav through `safeuav bench --backend gpu`
(its own warm-up and median), ncnn through ../shared/peers/gpu_peers.py's `ncnn_rows` (the PyTorch
peer definition exported with pnnx, 5 warm-up runs, median). Here the device is lavapipe, Mesa's
software Vulkan on this machine's CPU cores: a CPU, not a GPU.

    V/bin/pip install ncnn pnnx
    cargo build --release
    V/bin/python tools/peers/ncnn_lavapipe.py [--nets small,large] [--iters 10] [--json FILE]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
sys.path.insert(0, os.path.join(ROOT, "..", "shared", "peers"))
from gpu_peers import ncnn_rows  # noqa: E402  (the peers' own ncnn harness, not a copy)

TARGET = {"small": 0.6, "large": 0.75}


def safeuav_median(binary, net, iters):
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        subprocess.run([binary, "bench", "--arch", net, "--backend", "gpu", "--iters", str(iters), "--json", f.name],
                       check=True, stdout=subprocess.DEVNULL)
        r = json.load(open(f.name))
    return r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "safeuav"))
    ap.add_argument("--nets", default="small,large")
    ap.add_argument("--iters", type=int, default=10, help="timed runs of each (Large on lavapipe: ~10 s each)")
    ap.add_argument("--json", help="write every row here")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for net in a.nets.split(","):
            ours = safeuav_median(a.bin, net, a.iters)
            peer = {r["mode"]: r for r in ncnn_rows(net, a.iters, tmp) if "mode" in r}
            if "fp32" not in peer:
                sys.exit(f"ncnn did not run ({ncnn_rows(net, 1, tmp)}): install ncnn and pnnx, and a Vulkan driver")
            med = ours["end_to_end"]["median_ms"]
            row = {"net": net, "device": ours["device"]["description"], "safeuav_median_ms": med,
                   "safeuav_build_ms": ours["end_to_end"]["build_ms"], "safeuav_first_frame_ms": ours["end_to_end"]["first_frame_ms"],
                   "ncnn_fp32_median_ms": peer["fp32"]["median_ms"], "ncnn_fp16_median_ms": peer.get("fp16", {}).get("median_ms"),
                   "ncnn_device": peer["fp32"]["device"], "ratio": med / peer["fp32"]["median_ms"], "target": TARGET.get(net)}
            rows.append(row)
            print(f"{net}: safeuav {med:.1f} ms, ncnn-Vulkan fp32 {row['ncnn_fp32_median_ms']:.1f} ms "
                  f"(fp16 {row['ncnn_fp16_median_ms'] or float('nan'):.1f}): {row['ratio']:.2f}x ncnn (target <= {row['target']})",
                  flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
