// Input normalisation of RGB8 frames on the GPU.
// Frames arrive as packed bytes (4 per u32), rows of WIDTH*3 bytes, frames one after another.

// The override constants and storage bindings, written from src/gpu/contract.rs (FRAME).
{{DECLARATIONS}}

fn byte_at(i: u32) -> u32 {
    return (rgb[i / 4u] >> ((i % 4u) * 8u)) & 255u;
}

// Pass 1 (MINMAX only): per-frame min and max by atomics; `ranges` is cleared to 0 before.
@compute @workgroup_size(64, 1, 1)
fn frame_range(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.y * ROW_INVOCATIONS + gid.x;
    if (p >= PIXELS) {
        return;
    }
    let frame = p / (WIDTH * HEIGHT);
    var lo = 255u;
    var hi = 0u;
    for (var c = 0u; c < 3u; c++) {
        let v = byte_at(p * 3u + c);
        lo = min(lo, v);
        hi = max(hi, v);
    }
    atomicMax(&ranges[2u * frame], 255u - lo);
    atomicMax(&ranges[2u * frame + 1u], hi);
}

@compute @workgroup_size(64, 1, 1)
fn normalize(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.y * ROW_INVOCATIONS + gid.x;
    if (p >= PIXELS) {
        return;
    }
    var lo = 0.0;
    var span = 255.0;
    if (MINMAX) {
        let frame = p / (WIDTH * HEIGHT);
        lo = f32(255u - atomicLoad(&ranges[2u * frame]));
        let hi = f32(atomicLoad(&ranges[2u * frame + 1u]));
        span = select(1.0, hi - lo, hi > lo);
    }
    if (GRAY) {
        // Luma of the frame's own R, G, B (the colour order does not matter).
        var luma = 0.0;
        let weights = vec3<f32>(0.299, 0.587, 0.114);
        for (var c = 0u; c < 3u; c++) {
            luma += weights[c] * ((f32(byte_at(p * 3u + c)) - lo) / span);
        }
        net_input[p * CHANNELS] = luma;
    } else {
        for (var c = 0u; c < 3u; c++) {
            let chan = select(c, 2u - c, BGR);
            net_input[p * CHANNELS + c] = (f32(byte_at(p * 3u + chan)) - lo) / span;
        }
    }
}
