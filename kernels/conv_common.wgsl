// Shared by both conv families (conv.wgsl: register tiles; conv_tiled.wgsl: workgroup tiles):
// the layer's shapes as override constants, the bindings, the tap-to-input mapping and the fused
// epilogue. src/gpu/kernels.rs puts this file in front of either family's source.
{{ENABLE_F16}}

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
// dst, skip and sum are arrays of vec4 where every pixel's channels of that slice start on a vec4
// and come in whole vec4s (the *_VEC4 flags), so the epilogue moves four channels an access (on
// lavapipe each access is a loop over the SIMD lanes, whatever its width).
// @if(DST_VEC4)
@group(0) @binding(3) var<storage, read_write> dst: array<vec4<{{DST_T}}>>;
// @end
// @if(!DST_VEC4)
@group(0) @binding(3) var<storage, read_write> dst: array<{{DST_T}}>;
// @end
// @if(SKIP_VEC4)
@group(0) @binding(4) var<storage, read> skip: array<vec4<{{SKIP_T}}>>;
// @end
// @if(!SKIP_VEC4)
@group(0) @binding(4) var<storage, read> skip: array<{{SKIP_T}}>;
// @end
// @if(SUM_VEC4)
@group(0) @binding(5) var<storage, read_write> sum: array<vec4<{{SUM_T}}>>;
// @end
// @if(!SUM_VEC4)
@group(0) @binding(5) var<storage, read_write> sum: array<{{SUM_T}}>;
// @end
// Numerical faults of the run, cleared before it and read back with the output: [0] stores that
// met a NaN, an infinity or a value beyond DST_T's range; [1] 65535 - the first such layer.
@group(0) @binding(6) var<storage, read_write> faults: array<atomic<u32>, 4>;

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
