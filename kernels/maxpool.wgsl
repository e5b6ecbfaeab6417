// 2x2 max pool, stride 2, NHWC slices: one invocation per output element.
{{ENABLE_F16}}

override IN_H: u32;
override IN_W: u32;
override IN_STRIDE: u32;
override IN_OFFSET: u32;
override CHANNELS: u32;
override OUT_STRIDE: u32;
override OUT_OFFSET: u32;
override TOTAL: u32;         // images * out pixels * channels
override ROW_INVOCATIONS: u32; // invocations per dispatch row (the grid is 2D past 65535 workgroups)

@group(0) @binding(0) var<storage, read> src: array<{{SRC_T}}>;
@group(0) @binding(1) var<storage, read_write> dst: array<{{DST_T}}>;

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
