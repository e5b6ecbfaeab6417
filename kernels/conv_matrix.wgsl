// Implicit GEMM on cooperative matrices (tensor cores: Vulkan VK_KHR_cooperative_matrix, Metal
// simdgroup matrices), f16 inputs with f32 accumulation, for the same convs as conv_tiled.wgsl.
//
// A workgroup is one subgroup (SG invocations: cooperative-matrix operations are subgroup-wide,
// so the selector offers this kernel only where the adapter's subgroup size is fixed). It owns a
// BM x BN output tile of TM x TN F x F accumulators (F: the adapter's square fragments, 16 or 8).
// Per tap and F input channels it stages the input tile A (BM pixels x F channels, gathered from
// NHWC, 0 outside the input) and the weight tile B (F channels x BN, rows of the [tap][ci][co_pad]
// packing) in workgroup memory, row-major, then multiplies them on the matrix units. The accumulators go through workgroup memory to the shared
// epilogue (bias, ReLU, crop/pad, skip add, concat slice, running sum, fault counters).
//
// Taps are skipped exactly as in conv_tiled.wgsl, by gemm_tap() (a transposed conv's parity from workgroup_id.z
// % 4; taps no output reaches): all uniform, so the matrix operations stay in uniform control flow.
// The shared part (overrides, bindings, source(), store()) is kernels/conv_common.wgsl; the
// builder puts `enable wgpu_cooperative_matrix;` in front of both (enables precede declarations).

const SG: u32 = {{SG}}u;         // invocations: one subgroup
const F: u32 = {{F}}u;           // fragment side: M = N = K of one matrix operation
const TM: u32 = {{TM}}u;         // F-pixel blocks per workgroup
const TN: u32 = {{TN}}u;         // F-channel blocks per workgroup
const BM: u32 = F * TM;          // pixels per workgroup
const BN: u32 = F * TN;          // output channels per workgroup

var<workgroup> a_mat: array<f16, {{A_LEN}}>;  // [m][k], BM x F
var<workgroup> b_mat: array<f16, {{B_LEN}}>;  // [k][n], F x BN
var<workgroup> c_mat: array<f32, {{C_LEN}}>;  // [m][n], BM x BN

// Grid coordinates of tile pixel m: image, grid row, grid column (GRID_W past the batch: a column
// store() refuses).
struct GridPixel {
    n: u32,
    gy: u32,
    gx: u32,
    ok: bool,
}

fn grid_pixel(m0: u32, m: u32) -> GridPixel {
    let grid = GRID_H * GRID_W;
    let at = m0 + m;
    let ok = at < IMAGES * grid;
    return GridPixel(at / grid, (at % grid) / GRID_W, select(GRID_W, at % GRID_W, ok), ok);
}

@compute @workgroup_size({{SG}}, 1, 1)
fn main_matrix(@builtin(local_invocation_index) l: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let m_total = IMAGES * GRID_H * GRID_W;
    // The dispatch grid counts 64-lane rows (kernels.rs grid_1d): one workgroup per row slot.
    let m0 = (wid.y * (ROW_INVOCATIONS / 64u) + wid.x) * BM;
    if (m0 >= m_total) {
        return;
    }
    let parity = select(0u, wid.z % 4u, MODE == 1u);
    let py = parity / 2u;
    let px = parity % 2u;
    let co0 = select(wid.z, wid.z / 4u, MODE == 1u) * BN;

    for (var i = l; i < BM * BN; i += SG) {
        c_mat[i] = 0.0;
    }
    workgroupBarrier();
    // @unroll(i, TM)
    // @unroll(j, TN)
    var acc_{i}_{j} = coopLoadT<coop_mat{{F}}x{{F}}<f32, C>>(&c_mat[{i}u * F * BN + {j}u * F], BN);
    // @end
    // @end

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
            for (var c0 = 0u; c0 < CIN; c0 += F) {
                workgroupBarrier();
                // Stage A: channel c0 + k of tile pixel m at a_mat[m * F + k] (0 outside).
                for (var e = l; e < BM * F; e += SG) {
                    let p = grid_pixel(m0, e / F);
                    let ci = c0 + e % F;
                    let iy = select(i32(p.gy * STRIDE) - PAD, i32(p.gy), MODE == 1u) + dy;
                    let ix = select(i32(p.gx * STRIDE) - PAD, i32(p.gx), MODE == 1u) + dx;
                    let ok = p.ok && ci < CIN && iy >= 0 && iy < i32(IN_H) && ix >= 0 && ix < i32(IN_W);
                    let at = select(0u, ((p.n * IN_H + u32(iy)) * IN_W + u32(ix)) * IN_STRIDE + IN_OFFSET + ci, ok);
                    a_mat[e] = select(f16(0.0), f16(src[at]), ok);
                }
                // Stage B: weight row c0 + k, channels co0 .. co0 + BN, at b_mat[k * BN + n].
                for (var e = l; e < F * BN; e += SG) {
                    let k = e / BN;
                    let co = co0 + e % BN;
                    let ok = c0 + k < CIN;
                    let w = weights[select(0u, ((w_tap + c0 + k) * COUT_PAD + co) / 4u, ok)];
                    b_mat[e] = select(f16(0.0), f16(w[co % 4u]), ok);
                }
                workgroupBarrier();
                // @unroll(i, TM)
                let a_{i} = coopLoadT<coop_mat{{F}}x{{F}}<f16, A>>(&a_mat[{i}u * F * F], F);
                // @end
                // @unroll(j, TN)
                let b_{j} = coopLoadT<coop_mat{{F}}x{{F}}<f16, B>>(&b_mat[{j}u * F], BN);
                // @end
                // @unroll(i, TM)
                // @unroll(j, TN)
                acc_{i}_{j} = coopMultiplyAdd(a_{i}, b_{j}, acc_{i}_{j});
                // @end
                // @end
            }
        }
    }

    workgroupBarrier();
    // @unroll(i, TM)
    // @unroll(j, TN)
    coopStoreT(acc_{i}_{j}, &c_mat[{i}u * F * BN + {j}u * F], BN);
    // @end
    // @end
    workgroupBarrier();
    // Epilogue: one vec4 of channels of one pixel per step.
    for (var e = l; e < BM * BN / 4u; e += SG) {
        let m = e / (BN / 4u);
        let g = e % (BN / 4u);
        let p = grid_pixel(m0, m);
        let at = m * BN + 4u * g;
        let acc = vec4<f32>(c_mat[at], c_mat[at + 1u], c_mat[at + 2u], c_mat[at + 3u]) + bias[co0 / 4u + g];
        let oy = select(p.gy, 2u * p.gy + py, MODE == 1u);
        let ox = select(p.gx, 2u * p.gx + px, MODE == 1u);
        store(p.n, oy, ox, p.gx, co0 / 4u + g, acc);
    }
}
