// Resize (nearest / linear, any coordinate transformation mode). The coordinate mapping is
// precomputed per dimension on the CPU into `taps`: for output coordinate c of dim k,
// taps[off[k] + c] = (i0, i1, w0, w1); i0 < 0 marks an extrapolated (tf_crop_and_resize) cell.
// Each output sums up to 2^rank weighted input elements (dims that are not resized have w1 = 0).

struct Params {
    n: u32,
    rank: u32,
    extrapolation: f32,
    _pad: u32,
    out_shape: array<vec4<u32>, 2>,
    in_strides: array<vec4<u32>, 2>,
    offsets: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> taps: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid;
    if (i >= p.n) { return; }
    var coord: array<u32, 8>;
    var rem = i;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let s = p.out_shape[k / 4][k % 4];
        coord[k] = rem % s;
        rem = rem / s;
    }
    var acc = 0.0;
    let ntaps = 1u << p.rank;
    for (var t = 0u; t < ntaps; t = t + 1u) {
        var w = 1.0;
        var off = 0u;
        for (var k = 0u; k < p.rank; k = k + 1u) {
            let e = taps[p.offsets[k / 4u][k % 4u] + coord[k]];
            if (e.x < 0.0) {
                y[i] = p.extrapolation;
                return;
            }
            let hi = ((t >> k) & 1u) == 1u;
            w = w * select(e.z, e.w, hi);
            off = off + u32(select(e.x, e.y, hi)) * p.in_strides[k / 4u][k % 4u];
        }
        if (w != 0.0) {
            acc = acc + w * x[off];
        }
    }
    y[i] = acc;
}
