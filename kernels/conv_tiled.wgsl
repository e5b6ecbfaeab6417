// Workgroup-tiled implicit GEMM for the same convs as conv.wgsl (3x3 with stride and dilation, the
// stride-2 transposed 3x3 by output parity, the 1x1 head), shaped for real GPUs.
//
// The conv is a GEMM: M = output pixels (of one parity grid for a transposed conv), N = output
// channels, K = taps x input channels. A workgroup of 64 invocations owns a BM x (4*BN4) output
// tile; per tap and chunk of BK input channels it stages the input tile A (BK x BM, gathered from
// NHWC: consecutive invocations read consecutive channels of a pixel) and the weight tile B (BK x
// BN4 vec4s, rows of the [tap][ci][co_pad] packing) in workgroup memory, then every invocation
// accumulates its TM pixels x TN vec4 register block from them. Each staged value is read from
// device memory once per workgroup instead of once per invocation.
//
// Invocation l owns pixels l / WN + WM * i and channel groups l % WN + WN * j: the B reads of one
// row are consecutive vec4s, the A reads broadcasts. A's rows are padded by one to keep the
// channel-major stores off a single bank.
//
// With DB (double buffering) the tiles have two halves: while one stage is computed from one half,
// the next stage's device reads are already issued into registers and then stored into the other
// half, so memory latency hides behind the FMAs and a stage needs one barrier instead of two.
//
// A transposed conv's output parity (py, px) comes from workgroup_id.z % 4: it decides which taps
// meet the parity's grid, the same for the whole workgroup, so taps are skipped uniformly and each
// parity is a dense sub-conv (no zeros inserted), as in conv.wgsl's main_phase. Taps that miss the
// input for every output pixel of the layer (dilation past a small map) are skipped too.
// The shared part (overrides, bindings, source(), store()) is kernels/conv_common.wgsl.

const WM: u32 = {{WM}}u;         // invocations along pixels
const WN: u32 = 64u / WM;        // invocations along channel groups
const TM: u32 = {{TM}}u;         // pixels per invocation
const TN: u32 = {{TN}}u;         // vec4 channel groups per invocation
const BK: u32 = {{BK}}u;         // input channels per stage
const BM: u32 = WM * TM;         // pixels per workgroup
const BMP: u32 = BM + 1u;        // padded row of the A tile
const BN4: u32 = WN * TN;        // vec4 channel groups per workgroup
const SPAN: u32 = 64u / BK;      // pixels one pass of 64 invocations stages
const A_HALF: u32 = BK * BMP;    // one stage of the A tile
const B_HALF: u32 = BK * BN4;    // one stage of the B tile
override CHUNKS: u32 = (CIN + BK - 1u) / BK;  // stages of one tap
override STAGES: u32 = KSIZE * KSIZE * CHUNKS;

var<workgroup> a_tile: array<f32, {{A_LEN}}>;        // [half][k][m], BK x BMP a half
var<workgroup> b_tile: array<vec4<f32>, {{B_LEN}}>;  // [half][k][n4], BK x BN4 a half

// The first stage at or after `s` whose tap is live, STAGES when none is left. A stage inside a
// tap (not its first chunk) belongs to the tap of the stage before it, which was live.
fn live_stage(s: u32, py: u32, px: u32) -> u32 {
    if (s % CHUNKS != 0u) {
        return s;
    }
    var t = s / CHUNKS;
    loop {
        if (t >= KSIZE * KSIZE || (gemm_tap(t / KSIZE, py, GRID_H, IN_H).live && gemm_tap(t % KSIZE, px, GRID_W, IN_W).live)) {
            break;
        }
        t++;
    }
    return t * CHUNKS;
}

@compute @workgroup_size(64, 1, 1)
fn main_tiled(@builtin(local_invocation_index) l: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let grid = GRID_H * GRID_W;
    let m_total = IMAGES * grid;
    let m0 = (wid.y * (ROW_INVOCATIONS / 64u) + wid.x) * BM;
    if (m0 >= m_total) {
        return;
    }
    // Parity of the output grid (transposed convs) and first channel group of the tile.
    let parity = select(0u, wid.z % 4u, MODE == 1u);
    let py = parity / 2u;
    let px = parity % 2u;
    let co4 = select(wid.z, wid.z / 4u, MODE == 1u) * BN4;

    // The pixels this invocation stages into A: m = l / BK + SPAN * r (with A_VEC4, four
    // channels a load: m = l / (BK / 4) + 4 * SPAN * r). Their input base (tap offsets are added
    // per tap) and image row, or !ok past the end of the batch.
    // @if(!A_VEC4)
    let kk = l % BK;
    let sl = l / BK;
    let span = SPAN;
    // @end
    // @if(A_VEC4)
    let kk = (l % (BK / 4u)) * 4u;
    let sl = l / (BK / 4u);
    let span = 4u * SPAN;
    // @end
    // @unroll(r, RA)
    let sm_{r} = m0 + sl + span * {r}u;
    let sok_{r} = sm_{r} < m_total;
    let sn_{r} = sm_{r} / grid;
    let sgy_{r} = (sm_{r} % grid) / GRID_W;
    let sgx_{r} = sm_{r} % GRID_W;
    let syb_{r} = select(i32(sgy_{r} * STRIDE) - PAD, i32(sgy_{r}), MODE == 1u);
    let sxb_{r} = select(i32(sgx_{r} * STRIDE) - PAD, i32(sgx_{r}), MODE == 1u);
    let srow_{r} = sn_{r} * IN_H;
    // @end

    // @unroll(i, TM)
    // @unroll(j, TN)
    var acc_{i}_{j} = bias[co4 + l % WN + WN * {j}u];
    // @end
    // @end

    let row4 = COUT_PAD / 4u;
    // @if(A_VEC4)
    // @unroll(r, RA)
    var pa_{r}: vec4<f32>;
    // @end
    // @end
    // @if(!A_VEC4)
    // @unroll(r, RA)
    var pa_{r}: f32;
    // @end
    // @end
    // @unroll(r, RB)
    var pb_{r}: vec4<f32>;
    // @end

    // @define(LOAD)
    // Stage `ls` into registers: A, input channels c0 + kk of this invocation's RA pixels at the
    // stage's tap (0 outside the input); B, BN4-vec4 weight rows c0 .. c0 + BK of the tap (0
    // past CIN).
    {
        let tap = ls / CHUNKS;
        let dy = gemm_tap(tap / KSIZE, py, GRID_H, IN_H).d;
        let dx = gemm_tap(tap % KSIZE, px, GRID_W, IN_W).d;
        let c0 = (ls % CHUNKS) * BK;
        let w_tap = tap * CIN;
        let ci = c0 + kk;
        // @unroll(r, RA)
        let iy_{r} = syb_{r} + dy;
        let ix_{r} = sxb_{r} + dx;
        let aok_{r} = sok_{r} && ci < CIN && iy_{r} >= 0 && iy_{r} < i32(IN_H) && ix_{r} >= 0 && ix_{r} < i32(IN_W);
        let at_{r} = select(0u, ((srow_{r} + u32(iy_{r})) * IN_W + u32(ix_{r})) * IN_STRIDE + IN_OFFSET + ci, aok_{r});
        // @if(!A_VEC4)
        pa_{r} = select(0.0, f32(src[at_{r}]), aok_{r});
        // @end
        // @if(A_VEC4)
        // CIN is a multiple of 4 here: the four channels are in or out together.
        pa_{r} = select(vec4<f32>(0.0), vec4<f32>(src[at_{r} / 4u]), aok_{r});
        // @end
        // @end
        // @unroll(r, RB)
        let be_{r} = l + 64u * {r}u;
        let bk_{r} = be_{r} / BN4;
        let bok_{r} = c0 + bk_{r} < CIN;
        let bat_{r} = select(0u, (w_tap + c0 + bk_{r}) * row4 + co4 + be_{r} % BN4, bok_{r});
        pb_{r} = select(vec4<f32>(0.0), vec4<f32>(weights[bat_{r}]), bok_{r});
        // @end
    }
    // @end

    // @define(STORE)
    // The registers into half `half` of the tiles (A channel-major).
    {
        let ah = half * A_HALF;
        let bh = half * B_HALF;
        // @unroll(r, RA)
        // @if(!A_VEC4)
        a_tile[ah + kk * BMP + sl + span * {r}u] = pa_{r};
        // @end
        // @if(A_VEC4)
        // @unroll(e, FOUR)
        a_tile[ah + (kk + {e}u) * BMP + sl + span * {r}u] = pa_{r}[{e}];
        // @end
        // @end
        // @end
        // @unroll(r, RB)
        b_tile[bh + l + 64u * {r}u] = pb_{r};
        // @end
    }
    // @end

    // @define(COMPUTE)
    // The register block from half `buf` of the tiles.
    {
        let ah = buf * A_HALF;
        let bh = buf * B_HALF;
        for (var k = 0u; k < BK; k++) {
            // @unroll(i, TM)
            let a_{i} = vec4<f32>(a_tile[ah + k * BMP + l / WN + WM * {i}u]);
            // @end
            // @unroll(j, TN)
            let b_{j} = b_tile[bh + k * BN4 + l % WN + WN * {j}u];
            // @end
            // @unroll(i, TM)
            // @unroll(j, TN)
            acc_{i}_{j} = fma(a_{i}, b_{j}, acc_{i}_{j});
            // @end
            // @end
        }
    }
    // @end

    // The stages: taps row-major, BK input channels at a time within a tap; dead taps skipped.
    var q = live_stage(0u, py, px);
    // @if(!DB)
    // One half: stage, barrier, compute, barrier before the next stage overwrites it.
    let half = 0u;
    let buf = 0u;
    loop {
        if (q >= STAGES) {
            break;
        }
        workgroupBarrier();
        let ls = q;
        // @use(LOAD)
        // @use(STORE)
        workgroupBarrier();
        // @use(COMPUTE)
        q = live_stage(q + 1u, py, px);
    }
    // @end
    // @if(DB)
    // Two halves: the next stage's device reads are in flight while this one is computed, and one
    // barrier a stage suffices (a half is overwritten only after every invocation passed the
    // barrier that followed its last reads).
    if (q < STAGES) {
        let ls = q;
        let half = 0u;
        // @use(LOAD)
        // @use(STORE)
    }
    workgroupBarrier();
    var buf = 0u;
    loop {
        if (q >= STAGES) {
            break;
        }
        let next = live_stage(q + 1u, py, px);
        if (next < STAGES) {
            let ls = next;
            // @use(LOAD)
        }
        // @use(COMPUTE)
        if (next < STAGES) {
            let half = buf ^ 1u;
            // @use(STORE)
        }
        workgroupBarrier();
        buf ^= 1u;
        q = next;
    }
    // @end

    // @unroll(i, TM)
    let m_{i} = m0 + l / WN + WM * {i}u;
    let n_{i} = m_{i} / grid;
    let gy_{i} = (m_{i} % grid) / GRID_W;
    // Past the batch: a grid column that store() refuses.
    let gx_{i} = select(GRID_W, m_{i} % GRID_W, m_{i} < m_total);
    let oy_{i} = select(gy_{i}, 2u * gy_{i} + py, MODE == 1u);
    let ox_{i} = select(gx_{i}, 2u * gx_{i} + px, MODE == 1u);
    // @unroll(j, TN)
    store(n_{i}, oy_{i}, ox_{i}, gx_{i}, co4 + l % WN + WN * {j}u, acc_{i}_{j});
    // @end
    // @end
}
