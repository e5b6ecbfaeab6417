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
// Channels are read CI_STEP at a time: 4 where every pixel's source channels start on a vec4 and
// come in whole vec4s (src is then array<vec4<SRC_T>>), else 1. On lavapipe every load whose
// address differs between invocations is a loop over the SIMD lanes, whatever its width, so one
// vec4 load instead of four scalar ones cuts that cost by four (Small: about 20 % a frame).
//
// Taps that fall wholly outside the input (padding, dilation past the map) are skipped.
// Placeholders in double braces are filled per adapter and precision by src/gpu/kernels.rs;
// shapes are override constants.
// The shared part (overrides, bindings, source(), store()) is kernels/conv_common.wgsl.

const PX: u32 = {{PX}}u;
const CI_STEP: u32 = {{CI_STEP}}u;

// CI_STEP source channels from element index i (component 0 only when CI_STEP is 1).
{{SRC_FN}}
const COV: u32 = {{COV}}u;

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

// Output column of grid column gx: itself, or for a transposed conv's column parity PXP
// (main_phase) 2 gx + PXP.
fn out_x(gx: u32) -> u32 {
    return select(gx, 2u * gx + {{PXP}}u, {{PHASE_ENTRY}}u == 1u);
}

// @define(EPILOGUE)
    // Every entry point's stores: a loop through a private array, once per invocation. Inlined once
    // per accumulator (32 copies at 16x8) the epilogue was most of a kernel's code, and lavapipe's
    // compile time grows with code (Small's build 1.0 s -> 0.42 s; the frame unchanged, 232.5 / 231.8
    // ms summed per-layer minimums). The array's memory traffic is paid once, not per FMA.
    var outs: array<vec4<f32>, PX * COV>;
    // @unroll(p, PX)
    // @unroll(j, COV)
    outs[{p}u * COV + {j}u] = acc_{p}_{j};
    // @end
    // @end
    for (var k = 0u; k < PX * COV; k++) {
        let gx = gx0 + k / COV;
        store(n, oy, out_x(gx), gx, co4 + k % COV, outs[k]);
    }
// @end

// @if(MAIN_ENTRY)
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
            for (var ci = 0u; ci < CIN; ci += CI_STEP) {
                // @unroll(p, PX)
                let v_{p} = read_src(base_{p} + ci) * mask_{p};
                // @end
                // @unroll(e, CI_STEP)
                {
                    // @unroll(j, COV)
                    let w_{j} = vec4<f32>(weights[w_at + {j}u]);
                    // @end
                    // @unroll(p, PX)
                    let a_{p} = vec4<f32>(v_{p}[{e}]);
                    // @unroll(j, COV)
                    acc_{p}_{j} = fma(a_{p}, w_{j}, acc_{p}_{j});
                    // @end
                    // @end
                    w_at += COUT_PAD / 4u;
                }
                // @end
            }
        }
    }

    // @use(EPILOGUE)
}
// @end

// @if(WINDOW_ENTRY)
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
        for (var ci = 0u; ci < CIN; ci += CI_STEP) {
            // @unroll(t, PX2)
            let v_{t} = read_src(base_{t} + ci) * mask_{t};
            // @end
            // @unroll(e, CI_STEP)
            {
                // @unroll(t, PX2)
                let a_{t} = vec4<f32>(v_{t}[{e}]);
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
            // @end
        }
    }
    // @use(EPILOGUE)
}
// @end

// @if(PHASE_ENTRY)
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
        for (var ci = 0u; ci < CIN; ci += CI_STEP) {
            // @unroll(t, PXW)
            let v_{t} = read_src(base_{t} + ci) * mask_{t};
            // @end
            // @unroll(e, CI_STEP)
            {
                // @unroll(t, PXW)
                let a_{t} = vec4<f32>(v_{t}[{e}]);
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
            // @end
        }
    }
    // @use(EPILOGUE)
}
// @end

