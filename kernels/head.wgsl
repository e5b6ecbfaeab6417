// The head's post-processing on the GPU: softmax over classes, argmax to a packed u8 class map.

// The override constants and storage bindings, written from src/gpu/contract.rs (HEAD).
{{DECLARATIONS}}

// Class of a pixel whose logits are not all finite: "unknown", never H (index 0), which is what
// an argmax over NaN would pick (every comparison with NaN is false).
const UNKNOWN: u32 = 255u;

fn not_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) == 0x7f800000u;
}

// In place over each pixel's CLASSES channels.
@compute @workgroup_size(64, 1, 1)
fn softmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.y * ROW_INVOCATIONS + gid.x;
    if (p >= PIXELS) {
        return;
    }
    var m = logits[p * CLASSES] * INV_TEMPERATURE;
    for (var c = 1u; c < CLASSES; c++) {
        m = max(m, logits[p * CLASSES + c] * INV_TEMPERATURE);
    }
    var total = 0.0;
    for (var c = 0u; c < CLASSES; c++) {
        total += exp(logits[p * CLASSES + c] * INV_TEMPERATURE - m);
    }
    for (var c = 0u; c < CLASSES; c++) {
        logits[p * CLASSES + c] = exp(logits[p * CLASSES + c] * INV_TEMPERATURE - m) / total;
    }
}

// One invocation per 4 pixels; first class on ties, as the CPU's argmax; UNKNOWN where a logit is
// NaN or infinite.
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
        var bad = not_finite(logits[p * CLASSES]);
        for (var c = 1u; c < CLASSES; c++) {
            bad = bad || not_finite(logits[p * CLASSES + c]);
            if (logits[p * CLASSES + c] > logits[p * CLASSES + best]) {
                best = c;
            }
        }
        if (bad) {
            best = UNKNOWN;
            atomicAdd(&faults[2], 1u);
        }
        packed |= best << (8u * k);
    }
    classes[q] = packed;
}
