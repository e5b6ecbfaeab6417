#!/usr/bin/env python3
"""Checks tools/gpu/summarize.py on made-up files (CI runs it: the GPU call's table must not be the
first place its arithmetic runs). The numbers are synthetic, chosen so every verdict occurs."""
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def bench(net, p, batch, median):
    return {"device": {"adapter": "Test GPU", "precision": p}, "net": {"arch": net, "batch": batch, "height": 240, "width": 320},
            "end_to_end": {"median_ms": median}}


def main():
    with tempfile.TemporaryDirectory() as out:
        # Small f32: a list of batches (as `bench --batch 1,8,16 --json` writes), faster than eager at 1
        # and slower at 16; Small f16: one report (batch 1 only: batch 16 is missing).
        json.dump([bench("small", "f32", 1, 2.0), bench("small", "f32", 8, 5.0), bench("small", "f32", 16, 30.0)],
                  open(os.path.join(out, "bench-small-f32.json"), "w"))
        json.dump(bench("small", "f16", 1, 1.0), open(os.path.join(out, "bench-small-f16.json"), "w"))
        open(os.path.join(out, "bench-large-f32.json"), "w").write("{ truncated")
        rows = [{"device": "Test GPU", "torch": "0"}]
        for mode, b, ms in [("fp32_tf32", 1, 4.0), ("fp32_tf32", 16, 20.0), ("fp16", 1, 3.0), ("graph_fp32_tf32", 1, 0.5),
                            ("fp32_strict", 1, 8.0)]:
            rows.append({"peer": "torch", "mode": mode, "net": "small", "batch": b, "median_ms": ms})
        rows.append({"peer": "ncnn", "net": "small", "skipped": "no Vulkan device"})
        json.dump(rows, open(os.path.join(out, "gpu_peers.json"), "w"))
        text = subprocess.run([sys.executable, os.path.join(HERE, "summarize.py"), out], check=True, capture_output=True,
                              text=True).stdout
    want = [
        "| small | 1 | f32 | 2.000 | 4.000 (fp32_tf32) | 0.50x | met | 8.000 | 0.500 |",
        "| small | 16 | f32 | 30.0 | 20.0 (fp32_tf32) | 1.50x | NOT met | — | — |",
        "| small | 1 | f16 | 1.000 | 3.000 (fp16) | 0.33x | met | — | — |",
        "| small | 8 | f32 | 5.000 | — (fp32_tf32) | — | (info) | — | — |",
        "| small b16 f16 vs eager fp16 | — | < 1x | missing |",
        "| small b1 f32 vs CUDA-graph replay (within 2x) | 4.00x | < 2x | NOT met |",
        "| large b1 f32 vs eager fp32_tf32 | — | < 1x | missing |",
        "<!-- bench-large-f32.json:",
        "2 of 9 targets met.",
    ]
    missing = [w for w in want if w not in text]
    if missing:
        print(text)
        sys.exit(f"summarize.py: expected lines not found: {missing}")
    print("summarize.py: ok")


if __name__ == "__main__":
    main()
