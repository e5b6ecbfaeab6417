#!/usr/bin/env python3
"""The issue-13 table from one tools/gpu/device_run.sh call: safeuav's bench medians against PyTorch's
(gpu_peers.py) on the same device, as ratios (ours / theirs; < 1 is faster), with each target's verdict.

    python3 tools/gpu/summarize.py OUT_DIR            # prints Markdown; device_run.sh writes OUT/summary.md

Reads OUT/bench-{small,large}-{f32,f16}.json (`safeuav bench --json`: one report, or a list with one per
batch) and OUT/gpu_peers.json. Standard library only (the device machine's python3 is enough). A missing
file or row is reported as missing, never guessed.
"""
import json
import os
import sys

NETS = ("small", "large")
BATCHES = (1, 8, 16)
# Our precision -> PyTorch's eager mode it must beat (issue 13's targets).
AGAINST = {"f32": "fp32_tf32", "f16": "fp16"}


def load(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        print(f"<!-- {os.path.basename(path)}: {e} -->")
        return None


def ours(out):
    """(net, precision, batch) -> (median ms, adapter, size) from the bench reports."""
    got = {}
    for net in NETS:
        for p in AGAINST:
            reports = load(os.path.join(out, f"bench-{net}-{p}.json"))
            if reports is None:
                continue
            for r in reports if isinstance(reports, list) else [reports]:
                n = r["net"]
                got[(net, p, n["batch"])] = (r["end_to_end"]["median_ms"], r["device"]["adapter"], (n["height"], n["width"]))
    return got


def theirs(out):
    """(net, mode, batch) -> median ms, and the device line, from gpu_peers.json."""
    rows = load(os.path.join(out, "gpu_peers.json")) or []
    device = rows[0].get("device", "?") if rows else "?"
    return {(r["net"], r["mode"], r["batch"]): r["median_ms"] for r in rows[1:] if "median_ms" in r and r.get("peer") == "torch"}, device


def verdict(ratio, limit):
    if ratio is None:
        return "missing"
    return "met" if ratio < limit else "NOT met"


def fmt(ms):
    return "—" if ms is None else (f"{ms:.3f}" if ms < 10 else f"{ms:.1f}")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.environ.get("OUT", ".")
    mine = ours(out)
    peers, device = theirs(out)
    adapters = sorted({v[1] for v in mine.values()})
    sizes = sorted({v[2] for v in mine.values()})
    print(f"Device (PyTorch): {device}; safeuav adapter(s): {', '.join(adapters) or 'none'}; "
          f"input sizes: {', '.join(f'{h}x{w}' for h, w in sizes) or 'none'}")
    if sizes and sizes != [(240, 320)]:
        print("\n**Sizes differ from gpu_peers.py's 240x320: the ratios below compare different work.**")
    print("\n| net | batch | precision | safeuav ms | PyTorch eager ms | ratio | target (< 1) | strict fp32 ms | CUDA graph ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    targets = []
    for net in NETS:
        for b in BATCHES:
            for p, mode in AGAINST.items():
                m = mine.get((net, p, b), (None,))[0]
                t = peers.get((net, mode, b))
                ratio = m / t if m is not None and t else None
                strict = peers.get((net, "fp32_strict", b)) if p == "f32" else None
                graph = peers.get((net, "graph_fp32_tf32", b)) if p == "f32" else None
                counted = b in (1, 16)
                v = verdict(ratio, 1.0) if counted else "(info)"
                if counted:
                    targets.append((f"{net} b{b} {p} vs eager {mode}", ratio, 1.0))
                r = "—" if ratio is None else f"{ratio:.2f}x"
                print(f"| {net} | {b} | {p} | {fmt(m)} | {fmt(t)} ({mode}) | {r} | {v} | {fmt(strict)} | {fmt(graph)} |")
    m = mine.get(("small", "f32", 1), (None,))[0]
    g = peers.get(("small", "graph_fp32_tf32", 1))
    targets.append(("small b1 f32 vs CUDA-graph replay (within 2x)", m / g if m is not None and g else None, 2.0))
    print("\n| target | ratio | limit | verdict |\n|---|---|---|---|")
    for name, ratio, limit in targets:
        r = "—" if ratio is None else f"{ratio:.2f}x"
        print(f"| {name} | {r} | < {limit:g}x | {verdict(ratio, limit)} |")
    met = sum(verdict(r, lim) == "met" for _, r, lim in targets)
    print(f"\n{met} of {len(targets)} targets met.")


if __name__ == "__main__":
    main()
