// 2x2 max pool, stride 2, NHWC slices: one invocation per output element.
{{ENABLE_F16}}

// The override constants and storage bindings, written from src/gpu/contract.rs (MAXPOOL).
{{DECLARATIONS}}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.y * ROW_INVOCATIONS + gid.x;
    if (i >= TOTAL) {
        return;
    }
    let c = i % CHANNELS;
    let pixel = i / CHANNELS;
    let ow = IN_W / 2u;
    let oh = IN_H / 2u;
    let x = pixel % ow;
    let y = (pixel / ow) % oh;
    let n = pixel / (ow * oh);
    let top = (n * IN_H + 2u * y) * IN_W + 2u * x;
    let at = IN_OFFSET + c;
    let a = max(src[top * IN_STRIDE + at], src[(top + 1u) * IN_STRIDE + at]);
    let b = max(src[(top + IN_W) * IN_STRIDE + at], src[(top + IN_W + 1u) * IN_STRIDE + at]);
    dst[pixel * OUT_STRIDE + OUT_OFFSET + c] = {{DST_T}}(max(a, b));
}
