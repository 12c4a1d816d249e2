@group(0) @binding(0) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> o: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> u: array<vec4<f32>, 4096>;
@group(0) @binding(3) var t: texture_2d<f32>;

var<workgroup> sh: array<vec4<f32>, 4096>;
@compute @workgroup_size(64)
fn ssbo_vary_u(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    //@repeat 256: acc += a[(l + {i}u * 64u) & 4095u];
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn shared_vary_u(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    //@repeat 256: acc += sh[(l + {i}u * 64u) & 4095u];
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn shared_store_u(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    //@repeat 256: sh[(l + {i}u * 64u) & 4095u] = acc; acc.x += 1.0;
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn barrier_u(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    //@repeat 64: workgroupBarrier(); acc.x += 1.0;
    o[g.x] = acc;
}
@compute @workgroup_size(256)
fn barrier_u256(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    //@repeat 64: workgroupBarrier(); acc.x += 1.0;
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn none_u(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    //@repeat 64: acc.x += 1.0;
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn bcast_u(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    //@repeat 256: acc += subgroupBroadcast(acc.yzwx, {i}u % 8u);
    o[g.x] = acc;
}
