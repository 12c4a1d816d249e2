// Normalisation ops.
// layernorm: rows of `len` elements with stride `inner` in a tensor viewed as [outer, len, inner]
//   (ONNX LayerNormalization: inner = 1, len = the flattened trailing dims; channel LayerNorm of
//   an NCHW map: len = C, inner = H * W). One invocation per row, two passes over it (shifted
//   sums for mean and variance, then the write): y = (x - mean) / sqrt(var + eps) * scale[k]
//   + bias[k]. Barrier-free; neighbouring invocations read neighbouring elements when inner > 1.
// batchnorm: inference BatchNormalization, a per-channel affine over [N, C, inner].

override HAS_BIAS: u32 = 1u;

#include "NormParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> scale: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: NormParams;

fn row(r: u32, base: u32) {
    // One pass for mean and variance, on values shifted by the row's first element: the shift
    // keeps E[(x-k)^2] - E[x-k]^2 from cancelling when the mean is large against the spread.
    let shift = x[base];
    var s = 0.0;
    var q = 0.0;
    for (var k = 0u; k < p.len; k++) {
        let d = x[base + k * p.inner] - shift;
        s += d;
        q += d * d;
    }
    let ms = s / f32(p.len);
    let mean = shift + ms;
    let inv = 1.0 / sqrt(max(q / f32(p.len) - ms * ms, 0.0) + p.eps);
    for (var k = 0u; k < p.len; k++) {
        let i = base + k * p.inner;
        var v = (x[i] - mean) * inv * scale[k];
        if (HAS_BIAS == 1u) { v += bias[k]; }
        y[i] = v;
    }
}

#include "common/rows.wgsl"
