// The scalar binary functions, by the op codes of `ops::elementwise::Binary` (its `code()`):
// shared by binary.wgsl (OP an override constant) and the generated fused elementwise kernels
// (the code a literal). 0 add, 1 sub, 2 mul, 3 div, 4 pow, 5 max, 6 min, 7 prelu (y: the
// slope), 8 mod (the divisor's sign, ONNX fmod=0), 9 fmod (C fmod, fmod=1); bool results as
// 0.0 / 1.0: 10 equal, 11 less, 12 less-or-equal, 13 greater, 14 greater-or-equal, and on bool
// operands (nonzero is true) 15 and, 16 or, 17 xor.

fn is_inf(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7fffffffu) == 0x7f800000u;
}

// A zero with v's sign (by bits: compilers may fold x * 0.0 to +0).
fn signed_zero(v: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(v) & 0x80000000u);
}

// C fmod: x - trunc(x / y) * y in one rounding (fma), the dividend's sign on a zero remainder;
// a finite x over an infinite y is x (the product would be inf * 0 = NaN).
fn fmod_c(x: f32, y: f32) -> f32 {
    if (is_inf(y) && !is_inf(x)) { return x; }
    let r = fma(-trunc(x / y), y, x);
    return select(r, signed_zero(x), r == 0.0);
}

fn binary_fn(op: u32, x: f32, y: f32) -> f32 {
    switch op {
        case 0u: { return x + y; }
        case 1u: { return x - y; }
        case 2u: { return x * y; }
        case 3u: { return x / y; }
        case 4u: {
            // pow for negative bases with integral exponents (ONNX semantics); WGSL pow is exp2(y*log2(x)).
            let m = pow(abs(x), y);
            let odd = abs(y - 2.0 * floor(y * 0.5)) == 1.0;
            return select(m, -m, x < 0.0 && odd && floor(y) == y);
        }
        case 5u: { return max(x, y); }
        case 6u: { return min(x, y); }
        case 7u: { return select(x, x * y, x < 0.0); }
        case 8u: {
            let r = fmod_c(x, y);
            // A nonzero remainder of the other sign moves by y; a zero one takes y's sign.
            if (r != 0.0 && ((r < 0.0) != (y < 0.0))) { return r + y; }
            return select(r, signed_zero(y), r == 0.0);
        }
        case 10u: { return select(0.0, 1.0, x == y); }
        case 11u: { return select(0.0, 1.0, x < y); }
        case 12u: { return select(0.0, 1.0, x <= y); }
        case 13u: { return select(0.0, 1.0, x > y); }
        case 14u: { return select(0.0, 1.0, x >= y); }
        case 15u: { return select(0.0, 1.0, x != 0.0 && y != 0.0); }
        case 16u: { return select(0.0, 1.0, x != 0.0 || y != 0.0); }
        case 17u: { return select(0.0, 1.0, (x != 0.0) != (y != 0.0)); }
        default: { return fmod_c(x, y); }
    }
}
