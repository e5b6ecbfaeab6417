// The head's post-processing on the GPU: softmax over classes, argmax to a packed u8 class map.

override PIXELS: u32;        // images * height * width
override CLASSES: u32;
override ROW_INVOCATIONS: u32;

@group(0) @binding(0) var<storage, read_write> logits: array<f32>;
@group(0) @binding(1) var<storage, read_write> classes: array<u32>; // 4 class indices per u32

// In place over each pixel's CLASSES channels.
@compute @workgroup_size(64, 1, 1)
fn softmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.y * ROW_INVOCATIONS + gid.x;
    if (p >= PIXELS) {
        return;
    }
    var m = logits[p * CLASSES];
    for (var c = 1u; c < CLASSES; c++) {
        m = max(m, logits[p * CLASSES + c]);
    }
    var total = 0.0;
    for (var c = 0u; c < CLASSES; c++) {
        total += exp(logits[p * CLASSES + c] - m);
    }
    for (var c = 0u; c < CLASSES; c++) {
        logits[p * CLASSES + c] = exp(logits[p * CLASSES + c] - m) / total;
    }
}

// One invocation per 4 pixels; first class on ties, as the CPU's argmax.
@compute @workgroup_size(64, 1, 1)
fn argmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let q = gid.y * ROW_INVOCATIONS + gid.x;
    if (q * 4u >= PIXELS) {
        return;
    }
    var packed = 0u;
    for (var k = 0u; k < 4u; k++) {
        let p = q * 4u + k;
        if (p >= PIXELS) {
            break;
        }
        var best = 0u;
        for (var c = 1u; c < CLASSES; c++) {
            if (logits[p * CLASSES + c] > logits[p * CLASSES + best]) {
                best = c;
            }
        }
        packed |= best << (8u * k);
    }
    classes[q] = packed;
}
