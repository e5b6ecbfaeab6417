// Copies every channel of one NHWC f32 tensor into a channel slice of another: the two-stage pipeline
// feeds the first net's output into the second net's input this way, without leaving the GPU.

// The override constants and storage bindings, written from src/gpu/contract.rs (CHANNELS).
{{DECLARATIONS}}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.y * ROW_INVOCATIONS + gid.x;
    if (i >= ITEMS) {
        return;
    }
    let p = i / SRC_CHANNELS;
    dst[p * DST_CHANNELS + DST_OFFSET + i % SRC_CHANNELS] = src[i];
}
