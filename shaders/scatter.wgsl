// ScatterND / ScatterElements with constant indices: the host sorts the updates by target
// (stably, so duplicates keep their order) into a CSR list: element i's updates are
// list[first[i] .. first[i + 1]]. Each output element starts from data and folds its updates
// in order by REDUCTION (0 none: the last one wins, 1 add, 2 mul, 3 max, 4 min): one writer
// per element, so the result is deterministic.

override REDUCTION: u32 = 0u;

#include "ScatterParams"

@group(0) @binding(0) var<storage, read> data: array<f32>;
@group(0) @binding(1) var<storage, read> updates: array<f32>;
@group(0) @binding(2) var<storage, read> first: array<u32>;
@group(0) @binding(3) var<storage, read> list: array<u32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;
@group(0) @binding(5) var<uniform> p: ScatterParams;

fn element(i: u32) {
    var v = data[i];
    for (var t = first[i]; t < first[i + 1u]; t++) {
        let u = updates[list[t]];
        switch REDUCTION {
            case 1u: { v = v + u; }
            case 2u: { v = v * u; }
            case 3u: { v = max(v, u); }
            case 4u: { v = min(v, u); }
            default: { v = u; }
        }
    }
    dst[i] = v;
}

#include "common/elements.wgsl"
