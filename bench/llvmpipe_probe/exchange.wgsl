@group(0) @binding(0) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> o: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> u: array<vec4<f32>, 4096>;
@group(0) @binding(3) var t: texture_2d<f32>;

@compute @workgroup_size(64)
fn bcast_v(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(subgroup_invocation_id) sl: u32) {
    var acc = vec4<f32>(f32(l));
    let ix = sl ^ 1u;
    //@repeat 256: acc = acc * 0.5 + subgroupBroadcast(acc, {i8}u);
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn shuffle_v(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(subgroup_invocation_id) sl: u32) {
    var acc = vec4<f32>(f32(l));
    let ix = sl ^ 1u;
    //@repeat 256: acc = acc * 0.5 + subgroupShuffle(acc, ix);
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn shufxor_v(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(subgroup_invocation_id) sl: u32) {
    var acc = vec4<f32>(f32(l));
    let ix = sl ^ 1u;
    //@repeat 256: acc = acc * 0.5 + subgroupShuffleXor(acc, 1u);
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn fma_v(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(subgroup_invocation_id) sl: u32) {
    var acc = vec4<f32>(f32(l));
    let ix = sl ^ 1u;
    //@repeat 256: acc = acc * 0.5 + acc.yzwx;
    o[g.x] = acc;
}
