// Copies every channel of one NHWC f32 tensor into a channel slice of another: the two-stage pipeline
// feeds the first net's output into the second net's input this way, without leaving the GPU.

override ITEMS: u32;         // pixels * SRC_CHANNELS
override SRC_CHANNELS: u32;
override DST_CHANNELS: u32;
override DST_OFFSET: u32;
override ROW_INVOCATIONS: u32;

@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.y * ROW_INVOCATIONS + gid.x;
    if (i >= ITEMS) {
        return;
    }
    let p = i / SRC_CHANNELS;
    dst[p * DST_CHANNELS + DST_OFFSET + i % SRC_CHANNELS] = src[i];
}
