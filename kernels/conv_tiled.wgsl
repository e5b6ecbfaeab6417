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

var<workgroup> a_tile: array<f32, {{A_LEN}}>;        // [k][m], BK x BMP
var<workgroup> b_tile: array<vec4<f32>, {{B_LEN}}>;  // [k][n4], BK x BN4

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
    for (var ky = 0u; ky < KSIZE; ky++) {
        // Row offset of the tap (dilation steps, or a transposed conv's half-step for this
        // parity); taps that miss the parity or every output's input are skipped.
        let row = gemm_tap(ky, py, GRID_H, IN_H);
        let dy = row.d;
        if (!row.live) {
            continue;
        }
        for (var kx = 0u; kx < KSIZE; kx++) {
            let col = gemm_tap(kx, px, GRID_W, IN_W);
            let dx = col.d;
            if (!col.live) {
                continue;
            }
            let w_tap = (ky * KSIZE + kx) * CIN;
            for (var c0 = 0u; c0 < CIN; c0 += BK) {
                workgroupBarrier();
                // Stage A: input channels c0 + kk of this invocation's RA pixels (0 outside).
                let ci = c0 + kk;
                // @unroll(r, RA)
                let iy_{r} = syb_{r} + dy;
                let ix_{r} = sxb_{r} + dx;
                let aok_{r} = sok_{r} && ci < CIN && iy_{r} >= 0 && iy_{r} < i32(IN_H) && ix_{r} >= 0 && ix_{r} < i32(IN_W);
                let at_{r} = select(0u, ((srow_{r} + u32(iy_{r})) * IN_W + u32(ix_{r})) * IN_STRIDE + IN_OFFSET + ci, aok_{r});
                // @if(!A_VEC4)
                a_tile[kk * BMP + sl + span * {r}u] = select(0.0, f32(src[at_{r}]), aok_{r});
                // @end
                // @if(A_VEC4)
                // CIN is a multiple of 4 here: the four channels are in or out together.
                let av_{r} = select(vec4<f32>(0.0), vec4<f32>(src[at_{r} / 4u]), aok_{r});
                // @unroll(e, FOUR)
                a_tile[(kk + {e}u) * BMP + sl + span * {r}u] = av_{r}[{e}];
                // @end
                // @end
                // @end
                // Stage B: weight rows c0 .. c0 + BK of the tap, BN4 vec4s each (0 past CIN).
                // @unroll(r, RB)
                let be_{r} = l + 64u * {r}u;
                let bk_{r} = be_{r} / BN4;
                let bok_{r} = c0 + bk_{r} < CIN;
                let bat_{r} = select(0u, (w_tap + c0 + bk_{r}) * row4 + co4 + be_{r} % BN4, bok_{r});
                b_tile[be_{r}] = select(vec4<f32>(0.0), vec4<f32>(weights[bat_{r}]), bok_{r});
                // @end
                workgroupBarrier();
                for (var k = 0u; k < BK; k++) {
                    // @unroll(i, TM)
                    let a_{i} = vec4<f32>(a_tile[k * BMP + l / WN + WM * {i}u]);
                    // @end
                    // @unroll(j, TN)
                    let b_{j} = b_tile[k * BN4 + l % WN + WN * {j}u];
                    // @end
                    // @unroll(i, TM)
                    // @unroll(j, TN)
                    acc_{i}_{j} = fma(a_{i}, b_{j}, acc_{i}_{j});
                    // @end
                    // @end
                }
            }
        }
    }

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
