// The out-of-domain guard's pooling (src/guard.rs): per channel group of one image of a tensor,
// the sum and the sum of squares of its values, which the host turns into a mean and a standard
// deviation. One workgroup per group: 64 invocations stride over the group's values, then a tree
// in workgroup memory adds their partial sums.
{{ENABLE_F16}}

// The override constants and storage bindings, written from src/gpu/contract.rs (GUARD).
{{DECLARATIONS}}

var<workgroup> part: array<vec2<f32>, 64>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let g = wid.x;
    var acc = vec2<f32>(0.0, 0.0);
    let n = PIXELS * PER_GROUP;
    for (var i = lid.x; i < n; i += 64u) {
        let v = f32(src[(i / PER_GROUP) * CHANNELS + g * PER_GROUP + i % PER_GROUP]);
        acc += vec2<f32>(v, v * v);
    }
    part[lid.x] = acc;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s = s >> 1u) {
        if (lid.x < s) {
            part[lid.x] += part[lid.x + s];
        }
        workgroupBarrier();
    }
    if (lid.x == 0u) {
        pooled[OUT_OFFSET + g] = part[0].x;
        pooled[OUT_OFFSET + GROUPS + g] = part[0].y;
    }
}
