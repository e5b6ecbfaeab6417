#!/usr/bin/env python3
"""Fail-safe probes of issues 9 and 24, run against a `safeuav` binary: every finding the CLI can reach.

    python3 tools/probes/failsafe.py [BIN]      (default: target/release/safeuav)

Prints a markdown table (probe, exit code, what happened). Standard library only, so it runs on
a fresh machine; the one probe that needs a PyTorch checkpoint uses tests/fixtures/hostile/.
Run it on an old build and a new one to get the before/after table of the issue note. Probes
that would need more memory than a probe should take run under `ulimit -v`.
"""
import json, os, shutil, signal, struct, subprocess, sys, tempfile
from array import array

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "target/release/safeuav"))
FRAMES = os.path.join(ROOT, "examples/frames")
rows = []


def run(args, limit_kb=None, stdout=None, stderr=None, env=None, timeout=600, rss=False):
    cmd = ([ "/usr/bin/time", "-f", "maxrss %M KB"] if rss else []) + [BIN] + args
    pre = None
    if limit_kb:
        import resource
        pre = lambda: resource.setrlimit(resource.RLIMIT_AS, (limit_kb * 1024, limit_kb * 1024))
    e = dict(os.environ, **(env or {}))
    try:
        p = subprocess.run(cmd, stdout=stdout or subprocess.PIPE, stderr=stderr or subprocess.PIPE, preexec_fn=pre,
                           env=e, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, "", "timed out"
    out = p.stdout.decode(errors="replace") if isinstance(p.stdout, bytes) else ""
    err = p.stderr.decode(errors="replace") if isinstance(p.stderr, bytes) else ""
    return p.returncode, out, err


def rc_text(rc):
    if rc is None:
        return "hang"
    if rc < 0:
        return f"killed by {signal.Signals(-rc).name}"
    return str(rc)


def last_line(err):
    lines = [l for l in err.strip().splitlines() if l.strip()]
    return (lines[-1] if lines else "").replace("|", "/")[:150]


def row(probe, rc, what):
    rows.append((probe, rc_text(rc), what))


# --- safetensors by hand (stdlib only) ---
def st_read(path):
    b = open(path, "rb").read()
    n = struct.unpack("<Q", b[:8])[0]
    header = json.loads(b[8:8 + n])
    data = b[8 + n:]
    meta = header.pop("__metadata__", {})
    tensors = {}
    for name, info in header.items():
        s, e = info["data_offsets"]
        tensors[name] = (info["dtype"], info["shape"], bytearray(data[s:e]))
    return meta, tensors


def st_write(path, meta, tensors, extra_bytes=None):
    """extra_bytes: (name, dtype, shape, nbytes) of a tensor whose data is a hole (sparse file)."""
    header, blobs, off = {"__metadata__": meta}, [], 0
    for name in sorted(tensors):
        dt, shape, data = tensors[name]
        header[name] = {"dtype": dt, "shape": shape, "data_offsets": [off, off + len(data)]}
        blobs.append(data)
        off += len(data)
    if extra_bytes:
        name, dt, shape, nbytes = extra_bytes
        header[name] = {"dtype": dt, "shape": shape, "data_offsets": [off, off + nbytes]}
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h)
        for b in blobs:
            f.write(b)
        if extra_bytes:
            f.truncate(8 + len(h) + off + extra_bytes[3])


def f32s(data):
    a = array("f")
    a.frombytes(bytes(data))
    return a


def seeded(d, task="hvo", arch="small", cin=3, name=None):
    path = os.path.join(d, name or f"{arch}-{task}-{cin}.safetensors")
    rc, _, err = run(["seeded-model", "--arch", arch, "--task", task, "--in-channels", str(cin), "-o", path])
    assert rc == 0, err
    return path


def hvo_share(png_dir, stem):
    """Share of H pixels in the class map, from the raw .npy (argmax of the logits, NaN -> H as the
    old engine's argmax treated it)."""
    npy = open(os.path.join(png_dir, stem + ".npy"), "rb").read()
    hl = struct.unpack("<H", npy[8:10])[0]
    a = f32s(npy[10 + hl:])
    h = 0
    for i in range(0, len(a), 3):
        p = a[i:i + 3]
        best = 0
        for c in (1, 2):
            if p[c] > p[best]:
                best = c
        h += best == 0
    return h / (len(a) // 3), sum(1 for v in a if v != v or v in (float("inf"), float("-inf")))


def main():
    d = tempfile.mkdtemp(prefix="safeuav-probes-")
    village = os.path.join(FRAMES, "village.png")
    try:
        probes(d, village)
        probes_landing(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    print(f"binary: {BIN}\n")
    print("| probe | exit | what happened |")
    print("| --- | --- | --- |")
    for p, rc, w in rows:
        print(f"| {p} | {rc} | {w} |")


def probes(d, village):
    small = seeded(d)
    meta, tensors = st_read(small)

    # 1. Huge finite weights.
    huge = {k: (dt, s, bytearray(array("f", [3e38] * (len(b) // 4)).tobytes())) for k, (dt, s, b) in tensors.items()}
    p = os.path.join(d, "huge.safetensors")
    st_write(p, meta, huge)
    for backend in ("cpu", "gpu"):
        out = os.path.join(d, f"huge-{backend}")
        rc, _, err = run(["infer", "--model", p, "--backend", backend, "--raw", "--size", "64x96", "--out", out, village])
        what = last_line(err)
        if rc == 0 and os.path.exists(os.path.join(out, "village.npy")):
            share, bad = hvo_share(out, "village")
            what = f"rc 0; {100 * share:.0f}% of pixels H, {bad} non-finite logits"
        row(f"1. weights 3e38, infer --backend {backend}", rc, what)
    # One weight 1e5 at f16.
    one = dict(tensors)
    dt, s, b = one["down1.weight"]
    a = f32s(b)
    a[0] = 1e5
    one["down1.weight"] = (dt, s, bytearray(a.tobytes()))
    p = os.path.join(d, "w1e5.safetensors")
    st_write(p, meta, one)
    out = os.path.join(d, "f16")
    rc, _, err = run(["infer", "--model", p, "--backend", "gpu", "--precision", "f16", "--raw", "--size", "64x96", "--out", out, village])
    what = last_line(err)
    if rc == 0:
        share, bad = hvo_share(out, "village")
        what = f"rc 0; {100 * share:.0f}% of pixels H, {bad} non-finite logits"
    row("1. one weight 1e5, infer --precision f16", rc, what)

    # 2. Outputs over inputs.
    ow = os.path.join(d, "ow")
    os.makedirs(ow)
    shutil.copy(village, os.path.join(ow, "a.png"))
    shutil.copy(village, os.path.join(ow, "a.hvo.png"))
    before = open(os.path.join(ow, "a.hvo.png"), "rb").read()
    rc, _, err = run(["infer", "--model", small, "--backend", "cpu", "--out", ow, os.path.join(ow, "a.png"), os.path.join(ow, "a.hvo.png")])
    same = open(os.path.join(ow, "a.hvo.png"), "rb").read() == before
    row("2. infer --out ow ow/a.png ow/a.hvo.png", rc, ("input a.hvo.png intact; " if same else "input a.hvo.png OVERWRITTEN; ") + last_line(err))
    depth = seeded(d, "depth")
    rgbd = seeded(d, "hvo", cin=4)
    s2 = os.path.join(d, "s2")
    os.makedirs(s2)
    shutil.copy(village, os.path.join(s2, "a.png"))
    subprocess.run(["cp", os.path.join(FRAMES, "farm.jpg"), os.path.join(s2, "a.stage1.jpg")])
    rc, _, err = run(["infer", "--model", depth, "--stage2", rgbd, "--backend", "cpu", "--raw", "--out", s2,
                      os.path.join(s2, "a.png"), os.path.join(s2, "a.stage1.jpg")])
    row("2. --stage2 --raw a.png a.stage1.jpg", rc, last_line(err) if rc else "rc 0: a.stage1.npy written twice (stage-1 depth, then frame 2's HVO)")

    # 3. Special files as outputs.
    fifo = os.path.join(d, "fifo")
    os.mkfifo(fifo)
    rc, _, err = run(["seeded-model", "--arch", "small", "--task", "hvo", "-o", fifo], timeout=60)
    kind = "still a FIFO" if stat_is(fifo, "fifo") else "REPLACED by a regular file"
    row("3. seeded-model -o FIFO", rc, f"{kind}; {last_line(err)}")
    null = os.path.join(d, "null")
    os.mknod(null, 0o666 | 0o020000, os.makedev(1, 3))
    rc, _, err = run(["bench", "--arch", "small", "--backend", "cpu", "--size", "16x24", "--iters", "1", "--json", null])
    kind = "still a char device" if stat_is(null, "chr") else "REPLACED by a regular file"
    row("3. bench --json <char device 1,3>", rc, f"{kind}; {last_line(err)}")

    # 4. Unbounded memory.
    p = os.path.join(d, "extra.safetensors")
    st_write(p, meta, tensors, extra_bytes=("junk", "F32", [3 << 28], 3 << 30))
    rc, _, err = run(["inspect", p], rss=True)
    row("4. inspect model + 3 GiB extra tensor", rc, peak(err))
    rc, _, err = run(["infer", "--model", p, "--backend", "cpu", "--out", os.path.join(d, "x"), village], rss=True)
    row("4. infer --model model + 3 GiB extra tensor", rc, peak(err))
    hostile = os.path.join(ROOT, "tests/fixtures/hostile/stride0.pth")
    if os.path.exists(hostile):
        rc, _, err = run(["inspect", hostile], rss=True)
        row("4. inspect 2 MB .pth with an unused stride-0 1e9-element tensor", rc, peak(err))
        rc, _, err = run(["convert", hostile, "-o", os.path.join(d, "h.safetensors")], rss=True)
        row("4. convert the same .pth", rc, peak(err))
    rc, _, err = run(["infer", "--model", "/dev/zero", "--out", os.path.join(d, "z"), village], limit_kb=2 << 20, timeout=120)
    row("4. infer --model /dev/zero (ulimit -v 2 GiB)", rc, last_line(err))
    rc, _, err = run(["bench", "--arch", "large", "--backend", "cpu", "--size", "4096x4096", "--iters", "1"], limit_kb=8 << 20, timeout=300)
    row("4. bench --arch large --backend cpu --size 4096x4096 (ulimit -v 8 GiB)", rc, last_line(err))

    # 5. Truncated images.
    jpg = open(os.path.join(FRAMES, "farm.jpg"), "rb").read()
    t = os.path.join(d, "trunc.jpg")
    open(t, "wb").write(jpg[: len(jpg) // 2])
    out = os.path.join(d, "tj")
    rc, _, err = run(["infer", "--model", small, "--backend", "cpu", "--out", out, t])
    row("5. infer a JPEG cut in half", rc, last_line(err) + ("" if rc else f"; wrote {sorted(os.listdir(out))}"))
    png = open(village, "rb").read()
    t = os.path.join(d, "trunc.png")
    open(t, "wb").write(png[: len(png) // 2])
    out = os.path.join(d, "tp")
    rc, _, err = run(["infer", "--model", small, "--backend", "cpu", "--out", out, village, t])
    written = sorted(os.listdir(out)) if os.path.isdir(out) else []
    row("5. infer good.png truncated.png", rc, f"{last_line(err)}; outputs written: {written}")

    # 6. convert and metadata.
    m2 = dict(meta, **{"safeuav.color_order": "bgr", "safeuav.normalize": "minmax-frame", "safeuav.inputs": "rgb,bogus"})
    p = os.path.join(d, "badmeta.safetensors")
    st_write(p, m2, tensors)
    o = os.path.join(d, "conv.safetensors")
    rc, _, err = run(["convert", p, "-o", o])
    kept = ""
    if rc == 0:
        m3, _ = st_read(o)
        kept = f"rc 0; color_order={m3.get('safeuav.color_order')} normalize={m3.get('safeuav.normalize')}"
    row("6. convert (bgr, minmax-frame, one malformed key)", rc, kept or last_line(err))
    p = os.path.join(d, "w1e5.safetensors")
    o = os.path.join(d, "w1e5-f16.safetensors")
    rc, _, err = run(["convert", p, "--dtype", "f16", "-o", o])
    row("6. convert --dtype f16 with a weight 1e5", rc, last_line(err) if rc else "rc 0: wrote a file holding inf")

    # 8. Temp files.
    long = os.path.join(d, "m" * 236 + ".safetensors")  # 248 characters, legal
    rc, _, err = run(["seeded-model", "--arch", "small", "--task", "hvo", "-o", long])
    row("8. seeded-model -o <248-character name>", rc, last_line(err) or "written")
    stale_dir = os.path.join(d, "stale")
    os.makedirs(stale_dir)
    dead = spawn_dead_pid()
    # The temporary names of the old engine and of the new one, as a killed run of each leaves them.
    stale = [os.path.join(stale_dir, f".m.safetensors.tmp{dead}"), os.path.join(stale_dir, f".suav-{dead}-0.tmp")]
    for s in stale:
        open(s, "w").write("left by a killed run")
    rc, _, err = run(["seeded-model", "--arch", "small", "--task", "hvo", "-o", os.path.join(stale_dir, "m.safetensors")])
    left = sorted(f for f in os.listdir(stale_dir) if f.startswith("."))
    row("8. stale temp files of a dead process, then a new save", rc, f"left: {left}")

    # 9. Full disk on stdout / stderr.
    with open("/dev/full", "w") as full:
        rc, _, err = run(["plan", "--arch", "small"], stdout=full)
        row("9. plan > /dev/full", rc, last_line(err))
        rc, _, err = run(["inspect", small, "--json"], stdout=full)
        row("9. inspect --json > /dev/full", rc, last_line(err))
        rc, _, _ = run(["infer", "--model", small, "--backend", "cpu", "--out", os.path.join(d, "full"), village], stderr=full)
        row("9. infer 2> /dev/full", rc, "")

    # 10. Minor.
    rc, _, err = run(["infer", "--model", small, "--adapter", "nonsense", "--size", "16x24", "--out", os.path.join(d, "ad"), village])
    row("10. infer --adapter nonsense (backend auto)", rc, last_line(err))
    hvo_ck = small
    rc, _, err = run(["convert", hvo_ck, "--depth-scale=-5", "-o", os.path.join(d, "ds.safetensors")])
    row("10. convert --depth-scale -5 on an HVO model", rc, last_line(err) or "rc 0")
    rc, out, err = run(["bench", "--arch", "large", "--model", small, "--backend", "cpu", "--size", "16x24", "--iters", "1"])
    row("10. bench --arch large --model small.safetensors", rc, (out.splitlines() or [""])[0][:120].replace("|", "/") if rc == 0 else last_line(err))
    rc, _, err = run(["bench", "--arch", "small", "--backend", "gpu", "--size", "16x24", "--iters", "1"], env={"SAFEUAV_TILES": ""})
    row("10. SAFEUAV_TILES='' bench --backend gpu", rc, last_line(err) if rc else "ran (empty = unset)")
    gray = seeded(d, "hvo", cin=1)
    out = os.path.join(d, "gray")
    rc, _, err = run(["infer", "--model", gray, "--backend", "cpu", "--out", out, village])
    row("10. infer a gray (Cin 1) model", rc, (last_line(err) if rc else "ran") + f"; out folder: {'exists, ' + str(os.listdir(out)) if os.path.isdir(out) else 'not created'}")


def probes_landing(d):
    """Issue 24 (fail safe II): land, eval, bench, tune and the tuning cache."""
    hvo = seeded(d, name="l-hvo.safetensors")
    data = os.path.join(d, "l-data")
    rc, _, err = run(["synth", "--out", data, "--count", "2", "--size", "48x64", "--split", "test", "--seed", "5"])
    assert rc == 0, err
    rgb = os.path.join(data, "rgb", "test_000000.png")
    keep = lambda p: open(p, "rb").read()
    for target in ("dataset.json", "rgb/test_000000.png"):
        path = os.path.join(data, target)
        before = keep(path)
        rc, _, err = run(["eval", "--model", hvo, "--data", data, "--backend", "cpu", "--json", path])
        row(f"eval --json over the dataset's {target}", rc, ("input kept; " if keep(path) == before else "INPUT REPLACED; ") + last_line(err))
    before = keep(hvo)
    rc, _, err = run(["bench", "--model", hvo, "--backend", "cpu", "--iters", "1", "--size", "16x16", "--json", hvo])
    row("bench --json over the model", rc, ("model kept; " if keep(hvo) == before else "MODEL REPLACED; ") + last_line(err))
    rc, _, err = run(["tune", "--model", hvo, "--cache", hvo, "--size", "16x16", "--budget", "1"])
    row("tune --cache over the model", rc, ("model kept; " if keep(hvo) == before else "MODEL REPLACED; ") + last_line(err))
    cam = os.path.join(data, "camera", "test_000000.json")
    before = keep(cam)
    rc, _, err = run(["land", "--model", hvo, "--camera", os.path.join(data, "camera"), "--backend", "cpu", "--size", "48x64", "--json", cam, rgb])
    row("land --json into its camera folder", rc, ("camera kept; " if keep(cam) == before else "CAMERA REPLACED; ") + last_line(err))
    rc, _, err = run(["land", "--model", hvo, "--backend", "cpu", rgb])
    row("land: a 48x64 frame at 240x320 (5x upscale)", rc, last_line(err))
    rc, _, err = run(["tune", "--arch", "small", "--budget", "1e300", "--cache", os.path.join(d, "t.json")])
    row("tune --budget 1e300", rc, last_line(err))
    for text in ("[1, 2, 3]", "{}", '{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "roll": 3}'):
        c = os.path.join(d, "cam.json")
        open(c, "w").write(text)
        rc, _, err = run(["land", "--model", hvo, "--backend", "cpu", "--size", "48x64", "--camera", c, rgb])
        row(f"land --camera holding {text}", rc, last_line(err))
    bad = os.path.join(d, "zz_bad.png")
    open(bad, "wb").write(keep(rgb)[:200])
    out = os.path.join(d, "l-out")
    rc, _, err = run(["land", "--model", hvo, "--backend", "cpu", "--size", "48x64", "--out", out, rgb, bad])
    row("land: a truncated second frame", rc, ("no output written; " if not os.path.exists(out) else "OUTPUTS WRITTEN; ") + last_line(err))
    rc, _, err = run(["land", "--model", hvo, "--backend", "cpu", "--size", "48x64", "--json", "/dev/full", rgb])
    row("land --json /dev/full", rc, last_line(err))
    desc = os.path.join(data, "dataset.json")
    v = json.loads(keep(desc))
    v["height"] = 1 << 40
    open(desc, "w").write(json.dumps(v))
    rc, _, err = run(["eval", "--model", hvo, "--data", data, "--backend", "cpu"])
    row("eval: dataset.json height 2^40", rc, last_line(err))
    rc, _, err = run(["eval", "--model", hvo, "--data", data, "--radius-m", "3"])
    row("eval --radius-m without --landing", rc, last_line(err))


def peak(err):
    """The last message line and the peak RSS that /usr/bin/time reported."""
    lines = [l for l in err.strip().splitlines() if l.strip()]
    rss = next((l for l in reversed(lines) if l.startswith("maxrss")), "")
    msg = next((l for l in reversed(lines) if not l.startswith(("maxrss", "Command exited"))), "")
    kb = int(rss.split()[1]) if rss else 0
    return f"peak RSS {kb / 1024:.0f} MiB; {msg.replace('|', '/')[:110]}"


def stat_is(path, kind):
    import stat
    m = os.lstat(path).st_mode
    return {"fifo": stat.S_ISFIFO, "chr": stat.S_ISCHR}[kind](m)


def spawn_dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


if __name__ == "__main__":
    main()
