// Shared by both conv families (conv.wgsl: register tiles; conv_tiled.wgsl: workgroup tiles):
// the layer's shapes as override constants, the bindings, the tap-to-input mapping and the fused
// epilogue. src/gpu/kernels.rs puts this file in front of either family's source.
{{ENABLE_F16}}

// The override constants and storage bindings, written from src/gpu/contract.rs (CONV).
{{DECLARATIONS}}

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

// One kernel tap along one axis of the GEMM families (conv_tiled.wgsl, conv_matrix.wgsl): the input
// offset of tap k from an output's base, and whether the tap is live — for a transposed conv it
// meets output parity `parity` ((parity + PAD - k) even), and it reaches the input for some output
// of the layer (grid positions 0..grid-1, of `size` inputs). Uniform: overrides and uniform values only.
struct Tap {
    d: i32,
    live: bool,
}

fn gemm_tap(k: u32, parity: u32, grid: u32, size: u32) -> Tap {
    let t = i32(parity) + PAD - i32(k);
    let d = select(i32(k * DILATION), t / 2, MODE == 1u);
    let lo = select(-PAD, 0, MODE == 1u);
    let hi = select(i32((grid - 1u) * STRIDE) - PAD, i32(grid) - 1, MODE == 1u);
    return Tap(d, !(MODE == 1u && (t & 1) != 0) && hi + d >= 0 && lo + d < i32(size));
}

// NaN or infinity, tested on the bits: WGSL lets a compiler assume floats are finite and fold
// `x != x` or `abs(x) > MAX` away, but not an integer test.
fn not_finite(v: vec4<f32>) -> vec4<bool> {
    return (bitcast<vec4<u32>>(v) & vec4<u32>(0x7f800000u)) == vec4<u32>(0x7f800000u);
}

fn fault() {
    atomicAdd(&faults[0], 1u);
    atomicMax(&faults[1], 65535u - LAYER);
}

// Channel e of group `co_group` is a real channel (the last group may be padding past COUT).
fn live(co_group: u32) -> vec4<bool> {
    return vec4<u32>(co_group * 4u) + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(COUT);
}

// The skip input's four channels of group `co_group` at `pixel` (0 past COUT).
fn read_skip(pixel: u32, co_group: u32) -> vec4<f32> {
    let at = pixel * SKIP_STRIDE + SKIP_OFFSET + co_group * 4u;
    // @if(SKIP_VEC4)
    return vec4<f32>(skip[at / 4u]);
    // @end
    // @if(!SKIP_VEC4)
    var v = vec4<f32>(0.0);
    for (var e = 0u; e < 4u && co_group * 4u + e < COUT; e++) {
        v[e] = f32(skip[at + e]);
    }
    return v;
    // @end
}

// Writes the real channels of `v` to dst, and to the running sum as SUM_MODE says.
fn write(pixel: u32, co_group: u32, v: vec4<f32>) {
    let at = pixel * OUT_STRIDE + OUT_OFFSET + co_group * 4u;
    let at_sum = pixel * SUM_STRIDE + SUM_OFFSET + co_group * 4u;
    // @if(DST_VEC4)
    dst[at / 4u] = vec4<{{DST_T}}>(v);
    // @end
    // @if(!DST_VEC4)
    for (var e = 0u; e < 4u && co_group * 4u + e < COUT; e++) {
        dst[at + e] = {{DST_T}}(v[e]);
    }
    // @end
    if (SUM_MODE == 0u) {
        return;
    }
    // @if(SUM_VEC4)
    if (SUM_MODE == 1u) {
        sum[at_sum / 4u] = vec4<{{SUM_T}}>(v);
    } else {
        sum[at_sum / 4u] = sum[at_sum / 4u] + vec4<{{SUM_T}}>(v);
    }
    // @end
    // @if(!SUM_VEC4)
    for (var e = 0u; e < 4u && co_group * 4u + e < COUT; e++) {
        if (SUM_MODE == 1u) {
            sum[at_sum + e] = {{SUM_T}}(v[e]);
        } else {
            sum[at_sum + e] = sum[at_sum + e] + {{SUM_T}}(v[e]);
        }
    }
    // @end
}

// Epilogue of one vec4 of output channels at one pixel: ReLU, valid region, skip add, running sum.
// The accumulator is checked before the ReLU (which could turn a NaN into 0), the stored value
// against DST_T's range (beyond it an f16 store would be infinite); both on real channels only (a
// group wholly past COUT, padding of the channel blocks, is not stored at all).
fn store(n: u32, oy: u32, x: u32, gx: u32, co_group: u32, acc: vec4<f32>) {
    let live = live(co_group);
    if (gx >= GRID_W || x >= OUT_W || !live.x) {
        return;
    }
    let inside = oy < VALID_H && x < VALID_W;
    let pixel = (n * OUT_H + oy) * OUT_W + x;
    var v = acc;
    if (RELU) {
        v = max(v, vec4<f32>(0.0));
    }
    v = select(vec4<f32>(0.0), v, inside);
    if (HAS_SKIP) {
        v += read_skip(pixel, co_group);
    }
    let bad = not_finite(acc) | not_finite(v) | (abs(v) > vec4<f32>({{DST_MAX}}));
    write(pixel, co_group, v);
    if (any(bad & live)) {
        fault();
    }
}
