"""WGSL shared by the generated convolution shaders (gen_conv2d_k3.py, gen_conv2d_k3_sg.py):
the epilogue constants, the uniform block (header + 4,091 weight vec4s, src/ops/conv.rs's
Row8Params and ROW8_WEIGHTS), the bindings, the activation / store epilogue and the zero-padded
vec4 row loader. One copy here, so the kernels cannot drift apart."""


def preamble(wg: int) -> str:
    return f"""override ACT: u32 = 0u; // 0 none, 1 relu, 2 leaky relu (alpha), 3 clip (alpha, beta)
override RES: u32 = 0u; // 0 none, 1 add residual before the activation, 2 after it
override WG: u32 = {wg}u;

struct Params {{
    n: u32, cin: u32, h: u32, w: u32,
    cout: u32, oh: u32, ow: u32, pt: u32,
    // blocks / chunks / total / owb: the kernel's work mapping (see its main).
    blocks: u32, chunks: u32, total: u32, owb: u32,
    cb0: u32, alpha: f32, beta: f32, _pad: u32,
    // This dispatch's input channels ci0 .. ci0 + ncin of cin (the op splits Cin into chunks
    // whose weights fit, accumulating through the residual binding).
    ci0: u32, ncin: u32, _p1: u32, _p2: u32,
    // wt[((cbl * ncin + ci) * KH + ky) * KW + kx] = vec4 over output channels 4 (cb0 + cbl) .. + 3.
    wt: array<vec4<f32>, 4091>,
}}

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> bias: array<f32>;
@group(0) @binding(2) var<storage, read> r: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> p: Params;

fn act(v: vec4<f32>) -> vec4<f32> {{
    switch ACT {{
        case 1u: {{ return max(v, vec4<f32>(0.0)); }}
        case 2u: {{ return select(v * p.alpha, v, v >= vec4<f32>(0.0)); }}
        case 3u: {{ return clamp(v, vec4<f32>(p.alpha), vec4<f32>(p.beta)); }}
        default: {{ return v; }}
    }}
}}

// Bias, residual and activation of the 4 output pixels at vec4 index i4; stored when in range.
fn put(i4: u32, ok: bool, v: vec4<f32>, bv: f32) {{
    if (!ok) {{ return; }}
    var o = v + vec4<f32>(bv);
    if (RES == 1u) {{ o += r[i4]; }}
    o = act(o);
    if (RES == 2u) {{ o += r[i4]; }}
    y[i4] = o;
}}

// The vec4 at column block cb of input row iy (both wrap when negative), zero outside.
fn ldv(plane: u32, iy: u32, cb: u32, w4: u32) -> vec4<f32> {{
    let ok = cb < w4 && iy < p.h;
    return select(vec4<f32>(0.0), x[plane + min(iy, p.h - 1u) * w4 + min(cb, w4 - 1u)], ok);
}}"""


def stores(R: int, P: int, guard: str = "") -> list:
    """The epilogue: each of the 4 output channels of block `cbl`, R rows x P pixels from the
    accumulators a<row>_<pixel>, as vec4 stores (`guard`: an extra condition, e.g. a live lane)."""
    comp = "xyzw"
    o = ["    let co0 = (p.cb0 + cbl) * 4u;"]
    for ln in range(4):
        o.append(f"    if ({guard}co0 + {ln}u < p.cout) {{")
        o.append(f"        let bv = bias[co0 + {ln}u];")
        for r_ in range(R):
            o.append(f"        let base{r_} = (((n * p.cout + co0 + {ln}u) * p.oh + oy + {r_}u) * p.ow + ox) / 4u;")
            o.append(f"        let okr{r_} = oy + {r_}u < p.oh;")
            for q in range(P // 4):
                vals = ", ".join(f"a{r_}_{4 * q + e}.{comp[ln]}" for e in range(4))
                o.append(f"        put(base{r_} + {q}u, okr{r_} && ox + {4 * q}u < p.ow, vec4<f32>({vals}), bv);")
        o.append("    }")
    return o
