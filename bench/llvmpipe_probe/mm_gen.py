import sys
VAR = eval(sys.argv[1])
HDR = """
struct P { rows: u32, k4: u32, n4: u32, nb: u32, total: u32, p0: u32, p1: u32, p2: u32 }
@group(0) @binding(0) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(5) var<uniform> p: P;
fn put(ok: bool, row: u32, col4: u32, acc: vec4<f32>) {
    if (!ok || row >= p.rows || col4 >= p.n4) { return; }
    y[row * p.n4 + col4] = acc;
}
"""
ENTRY = """@compute @workgroup_size(16)
fn NAME(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let t = (wid.x + wid.y * nwg.x) * 16u + lid;
    let live = t < p.total;
    let s = min(t, p.total - 1u) / 8u;
    let lane = lid % 8u;
    let last = p.rows - 1u;
"""
def sg(cols, name):
    o = [ENTRY.replace("NAME", name)]
    o.append("    let cb = s % p.nb;\n    let row0 = ((s / p.nb) * 8u + lane) * 8u;")
    for i in range(8): o.append(f"    let ar{i} = min(row0 + {i}u, last) * p.k4;")
    for i in range(8):
        for h in range(cols): o.append(f"    var acc{i}_{h} = vec4<f32>(0.0);")
    loads = 4 * cols // 8
    o.append("    for (var kk = 0u; kk < p.k4; kk++) {")
    for j in range(loads):
        o.append(f"        let f{j} = {8*j}u + lane;")
        o.append(f"        let bl{j} = b[(kk * 4u + f{j} / {cols}u) * p.n4 + cb * {cols}u + f{j} % {cols}u];")
    for e in range(4):
        for h in range(cols):
            f = e * cols + h
            o.append(f"        let b{e}{h} = subgroupBroadcast(bl{f//8}, {f%8}u);")
    for i in range(8):
        o.append(f"        let a{i} = a[ar{i} + kk];")
        for h in range(cols):
            o.append(f"        acc{i}_{h} += a{i}.x * b0{h} + a{i}.y * b1{h} + a{i}.z * b2{h} + a{i}.w * b3{h};")
    o.append("    }")
    for i in range(8):
        for h in range(cols): o.append(f"    put(live, row0 + {i}u, cb * {cols}u + {h}u, acc{i}_{h});")
    o.append("}")
    return "\n".join(o)

def t2d(gr, gc, r, c4, name):
    LA, LB = 8 // gr, 8 // gc
    assert r % LA == 0 and (4 * c4) % LB == 0
    R, C4 = gr * r, gc * c4
    sa, sb = r // LA, 4 * c4 // LB
    o = [ENTRY.replace("NAME", name)]
    o.append(f"    let cb = s % p.nb;\n    let rbase = (s / p.nb) * {R}u;")
    o.append(f"    let rg = lane / {gc}u;\n    let cg = lane % {gc}u;")
    # loading side
    for s_ in range(sa):
        o.append(f"    let la{s_} = min(rbase + (lane / {LA}u) * {r}u + {s_ * LA}u + lane % {LA}u, last) * p.k4;")
    for s_ in range(sb):
        o.append(f"    let tb{s_} = {s_ * LB}u + lane % {LB}u;")
        o.append(f"    let lb{s_} = (tb{s_} / {c4}u) * p.n4 + cb * {C4}u + (lane / {LB}u) * {c4}u + tb{s_} % {c4}u;")
    for j in range(LA): o.append(f"    let sa{j} = rg * {LA}u + {j}u;")
    for j in range(LB): o.append(f"    let sb{j} = cg * {LB}u + {j}u;")
    for i in range(r):
        for h in range(c4): o.append(f"    var acc{i}_{h} = vec4<f32>(0.0);")
    o.append("    for (var kk = 0u; kk < p.k4; kk++) {")
    for s_ in range(sa): o.append(f"        let va{s_} = a[la{s_} + kk];")
    for s_ in range(sb): o.append(f"        let vb{s_} = b[kk * 4u * p.n4 + lb{s_}];")
    for t in range(4 * c4):
        e, h = t // c4, t % c4
        o.append(f"        let b{e}{h} = subgroupShuffle(vb{t // LB}, sb{t % LB});")
    for i in range(r):
        o.append(f"        let a{i} = subgroupShuffle(va{i // LA}, sa{i % LA});")
        for h in range(c4):
            o.append(f"        acc{i}_{h} += a{i}.x * b0{h} + a{i}.y * b1{h} + a{i}.z * b2{h} + a{i}.w * b3{h};")
    o.append("    }")
    for i in range(r):
        for h in range(c4): o.append(f"    put(live, rbase + rg * {r}u + {i}u, cb * {C4}u + cg * {c4}u + {h}u, acc{i}_{h});")
    o.append("}")
    return "\n".join(o)

src = HDR + sg(4, "sg4") + "\n" + sg(2, "sg2") + "\n"
variants = {}
for (gr, gc, r, c4) in VAR:
    nm = f"t{gr}{gc}r{r}c{c4}"
    src += t2d(gr, gc, r, c4, nm) + "\n"
    variants[nm] = (gr*r, gc*c4*4)
open("mm.wgsl","w").write(src)
args = ["sg4:0:64:16", "sg2:0:64:8"] + [f"{k}:0:{v[0]}:{v[1]}" for k, v in variants.items()]
print(" ".join(args))
