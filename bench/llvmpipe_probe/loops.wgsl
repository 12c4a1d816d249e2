@group(0) @binding(0) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> o: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> u: array<vec4<f32>, 4096>;
@group(0) @binding(3) var t: texture_2d<f32>;

@compute @workgroup_size(64)
fn ssbo_vary(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32) {
    var acc = vec4<f32>(0.0);
    for (var i = 0u; i < 256u; i++) { acc += a[(l + i * 64u) & 4095u]; }
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn ssbo_unif(@builtin(global_invocation_id) g: vec3<u32>, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    for (var i = 0u; i < 256u; i++) { acc += a[(w.x + i * 64u) & 4095u]; }
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn ubo_vary(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32) {
    var acc = vec4<f32>(0.0);
    for (var i = 0u; i < 256u; i++) { acc += u[(l + i * 64u) & 4095u]; }
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn ubo_unif(@builtin(global_invocation_id) g: vec3<u32>, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    for (var i = 0u; i < 256u; i++) { acc += u[(w.x + i * 64u) & 4095u]; }
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn tex_vary(@builtin(global_invocation_id) g: vec3<u32>, @builtin(local_invocation_index) l: u32) {
    var acc = vec4<f32>(0.0);
    for (var i = 0u; i < 256u; i++) { acc += textureLoad(t, vec2<u32>(l, i & 63u), 0); }
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn tex_unif(@builtin(global_invocation_id) g: vec3<u32>, @builtin(workgroup_id) w: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    for (var i = 0u; i < 256u; i++) { acc += textureLoad(t, vec2<u32>(w.x & 63u, i & 63u), 0); }
    o[g.x] = acc;
}
@compute @workgroup_size(64)
fn none(@builtin(global_invocation_id) g: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    for (var i = 0u; i < 256u; i++) { acc = acc * 1.0001 + vec4<f32>(f32(i)); }
    o[g.x] = acc;
}
