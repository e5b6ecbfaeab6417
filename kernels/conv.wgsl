// 3x3 conv (stride, dilation), stride-2 transposed 3x3 by output parity, and the 1x1 head.
//
// Register-blocked direct conv over NHWC: one invocation computes PX output pixels along a row times
// 4*COV output channels, as vec4 accumulators. The output-channel block comes from workgroup_id.z, so
// every weight load is uniform across the workgroup. Weights are packed [tap][ci][co] with co padded
// to a multiple of 4*COV.
//
// Entry points: `main` (any 3x3 conv or the 1x1 head), `main_window` (stride-1 convs, sliding
// window), `main_phase` (transposed convs, MODE 1). A transposed conv's output row oy = 2*qy + py
// only meets kernel rows ky with (oy + PAD - ky) even, and likewise for columns, so each output
// parity is a dense sub-conv over the q grid; no zeros are inserted. Large's crop = the q grid stops
// at h (never computes row 2h); Small's pad = rows/cols >= VALID_* store 0 before the skip add.
//
// Taps that fall wholly outside the input (padding, dilation past the map) are skipped.
// Placeholders in double braces are filled per adapter and precision by src/gpu/kernels.rs;
// shapes are override constants.
{{ENABLE_F16}}

const PX: u32 = {{PX}}u;
const COV: u32 = {{COV}}u;

override MODE: u32;          // 0 = conv, 1 = transposed conv (stride 2, main_phase only)
override KSIZE: u32;         // 3, or 1 for the head
override STRIDE: u32;
override DILATION: u32;
override PAD: i32;
override IN_H: u32;
override IN_W: u32;
override IN_STRIDE: u32;     // channels per pixel of the source tensor
override IN_OFFSET: u32;     // first channel of the source slice
override CIN: u32;
override GRID_H: u32;        // rows of the dispatch grid (output rows, or q rows for MODE 1)
override GRID_W: u32;
override OUT_H: u32;
override OUT_W: u32;
override OUT_STRIDE: u32;
override OUT_OFFSET: u32;
override COUT: u32;
override COUT_PAD: u32;      // COUT rounded up to 4*COV
override IMAGES: u32;
override ROW_INVOCATIONS: u32; // invocations per dispatch row (the grid is 2D past 65535 workgroups)
override RELU: bool;
override VALID_H: u32;       // outside [0, VALID_H) x [0, VALID_W) the conv value is 0
override VALID_W: u32;
override HAS_SKIP: bool;     // add skip[pixel, SKIP_OFFSET + co] after the ReLU
override SKIP_STRIDE: u32;
override SKIP_OFFSET: u32;
override SUM_MODE: u32;      // 0 none, 1 sum = value, 2 sum += value
override SUM_STRIDE: u32;
override SUM_OFFSET: u32;
override LAYER: u32;         // plan index, reported when this layer computes a non-finite value

@group(0) @binding(0) var<storage, {{SRC_ACCESS}}> src: array<{{SRC_T}}>;
@group(0) @binding(1) var<storage, read> weights: array<vec4<{{W_T}}>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> dst: array<{{DST_T}}>;
@group(0) @binding(4) var<storage, read> skip: array<{{SKIP_T}}>;
@group(0) @binding(5) var<storage, read_write> sum: array<{{SUM_T}}>;
// Numerical faults of the run, cleared before it and read back with the output: [0] stores that
// met a NaN, an infinity or a value beyond DST_T's range; [1] 65535 - the first such layer.
@group(0) @binding(6) var<storage, read_write> faults: array<atomic<u32>, 4>;

// The invocation's tile: PX grid columns from gx0 on grid row gy of image n (the dispatch grid is
// 2D past 65535 workgroups, so the linear index folds gid.y in).
struct Tile {
    valid: bool,
    gx0: u32,
    gy: u32,
    n: u32,
}

fn tile_at(gid: vec3<u32>) -> Tile {
    let tiles_x = (GRID_W + PX - 1u) / PX;
    let tile = gid.y * ROW_INVOCATIONS + gid.x;
    let row = tile / tiles_x;
    return Tile(tile < tiles_x * GRID_H * IMAGES, (tile % tiles_x) * PX, row % GRID_H, row / GRID_H);
}

// Input coordinate read by tap k of output coordinate o, or -1.
fn source(o: u32, k: u32, n: u32) -> i32 {
    var i: i32;
    if (MODE == 0u) {
        i = i32(o * STRIDE + k * DILATION) - PAD;
    } else {
        let t = i32(o) + PAD - i32(k);
        if ((t & 1) != 0) {
            return -1;
        }
        i = t >> 1u;
    }
    return select(-1, i, i >= 0 && i < i32(n));
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tile = tile_at(gid);
    if (!tile.valid) {
        return;
    }
    let gx0 = tile.gx0;
    let n = tile.n;
    let oy = tile.gy;
    let co4 = wid.z * COV;

    // Accumulators and per-pixel state are unrolled into named registers (`// @unroll(v, N)` repeats
    // its lines with {v} = 0..N-1): private arrays indexed in loops end up in memory on some drivers.
    // @unroll(p, PX)
    // @unroll(j, COV)
    var acc_{p}_{j} = bias[co4 + {j}u];
    // @end
    let ox_{p} = gx0 + {p}u;
    // @end

    for (var ky = 0u; ky < KSIZE; ky++) {
        let iy = source(oy, ky, IN_H);
        if (iy < 0) {
            continue;
        }
        let row_base = (n * IN_H + u32(iy)) * IN_W;
        for (var kx = 0u; kx < KSIZE; kx++) {
            // Invalid pixels read element 0 and are masked to zero: no branch in the inner loop.
            var any = false;
            // @unroll(p, PX)
            let ix_{p} = source(ox_{p}, kx, IN_W);
            let ok_{p} = ix_{p} >= 0 && gx0 + {p}u < GRID_W;
            any = any || ok_{p};
            let base_{p} = select(0u, (row_base + u32(ix_{p})) * IN_STRIDE + IN_OFFSET, ok_{p});
            let mask_{p} = select(0.0, 1.0, ok_{p});
            // @end
            if (!any) {
                continue;
            }
            var w_at = ((ky * KSIZE + kx) * CIN * COUT_PAD) / 4u + co4;
            for (var ci = 0u; ci < CIN; ci++) {
                // @unroll(j, COV)
                let w_{j} = vec4<f32>(weights[w_at + {j}u]);
                // @end
                // @unroll(p, PX)
                let a_{p} = vec4<f32>(f32(src[base_{p} + ci]) * mask_{p});
                // @unroll(j, COV)
                acc_{p}_{j} = fma(a_{p}, w_{j}, acc_{p}_{j});
                // @end
                // @end
                w_at += COUT_PAD / 4u;
            }
        }
    }

    // @unroll(p, PX)
    // @unroll(j, COV)
    store(n, oy, ox_{p}, gx0 + {p}u, co4 + {j}u, acc_{p}_{j});
    // @end
    // @end
}

// Stride-1 convs with small dilation D as a sliding window: per kernel row and input channel,
// PX+2D input values serve all three taps of PX outputs (PX+2D loads, not 3*PX). D is baked into
// the source ({{WIN_D}}) because the window offsets must be constants of the unrolled code.
@compute @workgroup_size(64, 1, 1)
fn main_window(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tile = tile_at(gid);
    if (!tile.valid) {
        return;
    }
    let gx0 = tile.gx0;
    let n = tile.n;
    let oy = tile.gy;
    let co4 = wid.z * COV;
    // @unroll(p, PX)
    // @unroll(j, COV)
    var acc_{p}_{j} = bias[co4 + {j}u];
    // @end
    // @end
    // @unroll(t, PX2)
    let x_{t} = i32(gx0 + {t}u) - {{WIN_D}};
    let ok_{t} = x_{t} >= 0 && x_{t} < i32(IN_W);
    let mask_{t} = select(0.0, 1.0, ok_{t});
    // @end
    let tap_step = CIN * COUT_PAD / 4u;
    for (var ky = 0u; ky < 3u; ky++) {
        let iy = i32(oy + ky * {{WIN_D}}u) - {{WIN_D}};
        if (iy < 0 || iy >= i32(IN_H)) {
            continue;
        }
        let row_base = (n * IN_H + u32(iy)) * IN_W;
        // @unroll(t, PX2)
        let base_{t} = select(0u, (row_base + u32(x_{t})) * IN_STRIDE + IN_OFFSET, ok_{t});
        // @end
        var w_at = ky * 3u * tap_step + co4;
        for (var ci = 0u; ci < CIN; ci++) {
            // @unroll(t, PX2)
            let a_{t} = vec4<f32>(f32(src[base_{t} + ci]) * mask_{t});
            // @end
            // @unroll(j, COV)
            let w0_{j} = vec4<f32>(weights[w_at + {j}u]);
            let w1_{j} = vec4<f32>(weights[w_at + tap_step + {j}u]);
            let w2_{j} = vec4<f32>(weights[w_at + 2u * tap_step + {j}u]);
            // @end
            // @unroll(p, PX)
            // @unroll(j, COV)
            acc_{p}_{j} = fma(a_{p}, w0_{j}, acc_{p}_{j});
            acc_{p}_{j} = fma(a_{p+{{WIN_D}}}, w1_{j}, acc_{p}_{j});
            acc_{p}_{j} = fma(a_{p+{{WIN_2D}}}, w2_{j}, acc_{p}_{j});
            // @end
            // @end
            w_at += COUT_PAD / 4u;
        }
    }
    // @unroll(p, PX)
    // @unroll(j, COV)
    store(n, oy, gx0 + {p}u, gx0 + {p}u, co4 + {j}u, acc_{p}_{j});
    // @end
    // @end
}

// Transposed conv, one output column parity per pipeline ({{PXP}} baked in): that parity meets one
// or two kernel columns at fixed input offsets, so a window of PX (+1) input columns serves them
// all, as in main_window. The row parity comes from workgroup_id.z (its kernel rows are chosen at
// run time by source()); the co block from workgroup_id.z / 2.
@compute @workgroup_size(64, 1, 1)
fn main_phase(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tile = tile_at(gid);
    if (!tile.valid) {
        return;
    }
    let gx0 = tile.gx0;
    let n = tile.n;
    let oy = 2u * tile.gy + wid.z % 2u;
    let co4 = (wid.z / 2u) * COV;
    // @unroll(p, PX)
    // @unroll(j, COV)
    var acc_{p}_{j} = bias[co4 + {j}u];
    // @end
    // @end
    // @unroll(t, PXW)
    let x_{t} = i32(gx0 + {t}u) + {{XOFF}};
    let ok_{t} = x_{t} >= 0 && x_{t} < i32(IN_W);
    let mask_{t} = select(0.0, 1.0, ok_{t});
    // @end
    let tap_step = CIN * COUT_PAD / 4u;
    for (var ky = 0u; ky < 3u; ky++) {
        let iy = source(oy, ky, IN_H);
        if (iy < 0) {
            continue;
        }
        let row_base = (n * IN_H + u32(iy)) * IN_W;
        // @unroll(t, PXW)
        let base_{t} = select(0u, (row_base + u32(x_{t})) * IN_STRIDE + IN_OFFSET, ok_{t});
        // @end
        var w_at = ky * 3u * tap_step + co4;
        for (var ci = 0u; ci < CIN; ci++) {
            // @unroll(t, PXW)
            let a_{t} = vec4<f32>(f32(src[base_{t} + ci]) * mask_{t});
            // @end
            // @unroll(j, COV)
            let wa_{j} = vec4<f32>(weights[w_at + {{KX0}}u * tap_step + {j}u]);
            {{SECOND_W}}
            // @end
            // @unroll(p, PX)
            // @unroll(j, COV)
            acc_{p}_{j} = fma(a_{p+{{T0}}}, wa_{j}, acc_{p}_{j});
            {{SECOND_FMA}}
            // @end
            // @end
            w_at += COUT_PAD / 4u;
        }
    }
    // @unroll(p, PX)
    // @unroll(j, COV)
    store(n, oy, 2u * (gx0 + {p}u) + {{PXP}}u, gx0 + {p}u, co4 + {j}u, acc_{p}_{j});
    // @end
    // @end
}

// NaN or infinity, tested on the bits: WGSL lets a compiler assume floats are finite and fold
// `x != x` or `abs(x) > MAX` away, but not an integer test.
fn not_finite(v: vec4<f32>) -> bool {
    return any((bitcast<vec4<u32>>(v) & vec4<u32>(0x7f800000u)) == vec4<u32>(0x7f800000u));
}

fn fault() {
    atomicAdd(&faults[0], 1u);
    atomicMax(&faults[1], 65535u - LAYER);
}

// Epilogue of one vec4 of output channels at one pixel: ReLU, valid region, skip add, running sum.
// The accumulator is checked before the ReLU (which could turn a NaN into 0), the stored value
// against DST_T's range (beyond it an f16 store would be infinite).
fn store(n: u32, oy: u32, x: u32, gx: u32, co_group: u32, acc: vec4<f32>) {
    if (gx >= GRID_W || x >= OUT_W) {
        return;
    }
    var bad = not_finite(acc);
    let inside = oy < VALID_H && x < VALID_W;
    let pixel = (n * OUT_H + oy) * OUT_W + x;
    var v = acc;
    if (RELU) {
        v = max(v, vec4<f32>(0.0));
    }
    v = select(vec4<f32>(0.0), v, inside);
    for (var e = 0u; e < 4u; e++) {
        let co = co_group * 4u + e;
        if (co >= COUT) {
            break;
        }
        var value = v[e];
        if (HAS_SKIP) {
            value += f32(skip[pixel * SKIP_STRIDE + SKIP_OFFSET + co]);
        }
        bad = bad || not_finite(vec4<f32>(value)) || abs(value) > {{DST_MAX}};
        dst[pixel * OUT_STRIDE + OUT_OFFSET + co] = {{DST_T}}(value);
        if (SUM_MODE == 1u) {
            sum[pixel * SUM_STRIDE + SUM_OFFSET + co] = {{SUM_T}}(value);
        } else if (SUM_MODE == 2u) {
            let at = pixel * SUM_STRIDE + SUM_OFFSET + co;
            sum[at] = sum[at] + {{SUM_T}}(value);
        }
    }
    if (bad) {
        fault();
    }
}
