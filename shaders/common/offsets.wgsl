// The offsets of element i of a row-major tensor of `rank` axes of `shape` (a uniform's
// MAX_RANK = 8 slots, 4 to a vec4) through three per-axis stride arrays (0 on an axis an
// operand broadcasts or lacks): the multi-index decoded once, from the last axis.
fn offsets3(i: u32, rank: u32, shape: array<vec4<u32>, 2>, s0: array<vec4<u32>, 2>,
            s1: array<vec4<u32>, 2>, s2: array<vec4<u32>, 2>) -> vec3<u32> {
    var rem = i;
    var o = vec3<u32>(0u);
    for (var d = i32(rank) - 1; d >= 0; d = d - 1) {
        let du = u32(d);
        let dim = shape[du / 4u][du % 4u];
        let k = rem % dim;
        rem = rem / dim;
        o = o + k * vec3<u32>(s0[du / 4u][du % 4u], s1[du / 4u][du % 4u], s2[du / 4u][du % 4u]);
    }
    return o;
}
