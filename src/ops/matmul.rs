//! Matrix multiply: ONNX `MatMul` (numpy batch broadcasting, 1-D promotion) and `Gemm`
//! (alpha, beta, transA, transB, unidirectionally broadcast C), both with the conv epilogue
//! (activation, residual add) fused, so `MatMul + Add (+ Relu)` is one dispatch.
//!
//! One shader (`matmul.wgsl`) serves both: A, B and C are read through element strides, so
//! transposes and broadcast batch dimensions cost nothing (`matmul_v4.wgsl`, the same with vec4
//! loads, takes row-major operands with K and N multiples of 4); each invocation computes a 4 x 4
//! output block with uniform loads of A (the row block comes from the workgroup id) and no
//! workgroup memory or barriers (see docs/performance.md).
//!
//! Inputs: `MatMul`: [a, b, (bias: broadcastable to the output, when `bias`), (residual: the
//! output shape, when `epilogue.residual`)]. `Gemm`: [a, b, (c, when `c`), (residual)].

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::conv::Epilogue;
use crate::ops::divide::{AxisMap, Division};
use crate::ops::elementwise::{broadcast_shape, broadcast_strides};
use crate::ops::matmul_gen;
use crate::ops::{check_output, dispatch_grid, non_empty, shapes, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, GpuTensor, Tensor};

const MAX_BATCH_RANK: usize = 8;

/// ONNX `MatMul`, optionally fused with a following `Add` (bias) and activation / residual.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct MatMul {
    /// Input 2 is added to the product (numpy-broadcast to the output shape).
    pub bias: bool,
    pub epilogue: Epilogue,
    /// B holds its values when `prepare` is called (a constant): the uniform-B kernel may read
    /// it back once into its uniform blocks.
    pub const_b: bool,
    /// The kernel of a constant-B product where two apply (the autotune's choice, `variants`);
    /// None: the op's own rule.
    pub kernel: Option<ConstBKernel>,
}

/// The kernels a constant-B product may take where both apply: the 2-D subgroup tile (B from
/// storage, the default) or the uniform-B kernels (B in the uniform block). Which is faster is
/// the adapter's: on one lavapipe host the tile by 1.2 - 1.4x, on another (whose storage loads
/// cost 10x) the uniform-B kernels by ~1.2x (docs/performance.md "Session 11").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConstBKernel {
    Sg2d,
    UniformB,
}

/// ONNX `Gemm`: y = alpha * A' B' + beta * C, A' = transA ? A^T : A, B' likewise.
#[derive(Clone, Debug, PartialEq)]
pub struct Gemm {
    pub alpha: f32,
    pub beta: f32,
    pub trans_a: bool,
    pub trans_b: bool,
    /// Input 2 is C (unidirectionally broadcastable to [M, N]).
    pub c: bool,
    pub epilogue: Epilogue,
}

impl Default for Gemm {
    fn default() -> Self {
        Gemm {
            alpha: 1.0,
            beta: 1.0,
            trans_a: false,
            trans_b: false,
            c: false,
            epilogue: Epilogue::none(),
        }
    }
}

/// A resolved product: batch dims, sizes and element strides of every operand.
#[derive(Clone, Debug)]
struct Plan {
    out: Vec<usize>,
    batch: Vec<usize>,
    m: usize,
    n: usize,
    k: usize,
    /// (m, k) strides of A and (k, n) strides of B within one batch.
    sa: [usize; 2],
    sb: [usize; 2],
    a_bs: Vec<usize>,
    b_bs: Vec<usize>,
    /// C's batch strides and (m, n) strides, when C is present.
    c: Option<(Vec<usize>, [usize; 2])>,
    alpha: f32,
    beta: f32,
}

/// Element strides of a row-major shape.
fn strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

/// Batch strides of an operand with batch dims `own` laid over the broadcast `batch`.
fn batch_strides(own: &[usize], own_strides: &[usize], batch: &[usize]) -> Vec<usize> {
    let off = batch.len() - own.len();
    (0..batch.len())
        .map(|i| {
            if i < off || own[i - off] == 1 {
                0
            } else {
                own_strides[i - off]
            }
        })
        .collect()
}

/// C's strides over the output (`out`, the final shape) mapped onto (batch, m, n).
fn c_strides(
    op: &str,
    c: &[usize],
    out: &[usize],
    batch_rank: usize,
    has_m: bool,
    has_n: bool,
) -> Result<(Vec<usize>, [usize; 2])> {
    non_empty(op, "C", c)?;
    if broadcast_shape(op, out, c).ok().as_deref() != Some(out) {
        return Err(Error::shape(
            op,
            "C",
            format!("a shape broadcastable to the output {out:?}"),
            format!("{c:?}"),
        ));
    }
    let s = broadcast_strides(c, out);
    let bs = s[..batch_rank].to_vec();
    let sm = if has_m { s[batch_rank] } else { 0 };
    let sn = if has_n { s[out.len() - 1] } else { 0 };
    Ok((bs, [sm, sn]))
}

impl MatMul {
    fn plan(&self, shapes: &[&[usize]]) -> Result<Plan> {
        let op = "MatMul";
        self.epilogue.expect_inputs(op, self.bias, shapes.len())?;
        let (a, b) = (shapes[0], shapes[1]);
        non_empty(op, "a", a)?;
        non_empty(op, "b", b)?;
        if a.is_empty() || b.is_empty() {
            return Err(Error::shape(
                op,
                if a.is_empty() { "a" } else { "b" },
                "rank >= 1",
                "a scalar",
            ));
        }
        // 1-D promotion: a [K] -> [1, K], b [K] -> [K, 1]; the added dims leave the output.
        let a2: Vec<usize> = if a.len() == 1 {
            vec![1, a[0]]
        } else {
            a.to_vec()
        };
        let b2: Vec<usize> = if b.len() == 1 {
            vec![b[0], 1]
        } else {
            b.to_vec()
        };
        let (m, k) = (a2[a2.len() - 2], a2[a2.len() - 1]);
        let (kb, n) = (b2[b2.len() - 2], b2[b2.len() - 1]);
        if k != kb {
            return Err(Error::shape(
                op,
                "b",
                format!("[.., {k}, N] (K = {k} from a {a:?})"),
                format!("{b:?}"),
            ));
        }
        let (ab, bb) = (&a2[..a2.len() - 2], &b2[..b2.len() - 2]);
        let batch = broadcast_shape(op, ab, bb)?;
        if batch.len() > MAX_BATCH_RANK {
            return Err(Error::shape(
                op,
                "a",
                format!("at most {MAX_BATCH_RANK} batch dimensions"),
                format!("{a:?}"),
            ));
        }
        let mut out = batch.clone();
        if a.len() > 1 {
            out.push(m);
        }
        if b.len() > 1 {
            out.push(n);
        }
        let (sa_all, sb_all) = (strides(&a2), strides(&b2));
        let c = if self.bias {
            Some(c_strides(
                op,
                shapes[2],
                &out,
                batch.len(),
                a.len() > 1,
                b.len() > 1,
            )?)
        } else {
            None
        };
        self.epilogue.check_residual(op, shapes, &out)?;
        Ok(Plan {
            a_bs: batch_strides(ab, &sa_all, &batch),
            b_bs: batch_strides(bb, &sb_all, &batch),
            sa: [k, 1],
            sb: [n, 1],
            out,
            batch,
            m,
            n,
            k,
            c,
            alpha: 1.0,
            beta: 1.0,
        })
    }
}

impl MatMul {
    /// Rows of the product (and of A, the bias and the residual with them) divide; B is read
    /// whole by every piece. A 1-D A has no rows to divide.
    fn division(&self, inputs: &[&[usize]]) -> Option<Division> {
        let out = self.plan(inputs).ok()?.out;
        let (a, b) = (inputs[0], inputs[1]);
        if a.len() < 2 {
            return None;
        }
        let m_axis = out.len() - if b.len() >= 2 { 2 } else { 1 };
        // Batch axes align to the right of the output's batch axes.
        let operand = |s: &[usize], whole_from: usize, rows: bool| -> Vec<AxisMap> {
            (0..s.len())
                .map(|j| match j {
                    j if j >= whole_from => AxisMap::Full,
                    j if rows && j == s.len() - 2 => AxisMap::Follow(m_axis),
                    j => AxisMap::Follow((m_axis + j).saturating_sub(s.len() - 2)),
                })
                .collect()
        };
        let mut maps = vec![
            operand(a, a.len() - 1, true),
            operand(b, b.len().saturating_sub(2), false),
        ];
        let broadcast = Division::broadcast(&inputs[2..], out.len())?;
        maps.extend(broadcast.inputs);
        Some(Division {
            axis: m_axis,
            granule: 1,
            inputs: maps,
            part: None,
            unbounded: Vec::new(),
            flat: false,
        })
    }
}

impl Gemm {
    /// Rows of A (untransposed: a transposed A's rows are not contiguous) and of the output
    /// divide; B is read whole, C as it broadcasts.
    fn division(&self, inputs: &[&[usize]]) -> Option<Division> {
        if self.trans_a || inputs.len() < 2 || inputs[0].len() != 2 {
            return None;
        }
        let mut maps = vec![
            vec![AxisMap::Follow(0), AxisMap::Full],
            vec![AxisMap::Full; inputs[1].len()],
        ];
        maps.extend(Division::broadcast(&inputs[2..], 2)?.inputs);
        Some(Division {
            axis: 0,
            granule: 1,
            inputs: maps,
            part: None,
            unbounded: Vec::new(),
            flat: false,
        })
    }
}

/// (rows, cols) of a 2-D Gemm operand as Gemm reads it: transposed when `trans`.
fn oriented(s: &[usize], trans: bool) -> (usize, usize) {
    if trans {
        (s[1], s[0])
    } else {
        (s[0], s[1])
    }
}

impl Gemm {
    fn plan(&self, shapes: &[&[usize]]) -> Result<Plan> {
        let op = "Gemm";
        self.epilogue.expect_inputs(op, self.c, shapes.len())?;
        let (a, b) = (shapes[0], shapes[1]);
        for (t, s) in [("A", a), ("B", b)] {
            if s.len() != 2 {
                return Err(Error::shape(op, t, "a 2-D matrix", format!("{s:?}")));
            }
            non_empty(op, t, s)?;
        }
        let ((m, k), (kb, n)) = (oriented(a, self.trans_a), oriented(b, self.trans_b));
        if k != kb {
            return Err(Error::shape(
                op,
                "B",
                format!("K = {k} rows (from A {a:?}, transA {})", self.trans_a),
                format!("{b:?} (transB {})", self.trans_b),
            ));
        }
        let out = vec![m, n];
        let c = if self.c {
            Some(c_strides(op, shapes[2], &out, 0, true, true)?)
        } else {
            None
        };
        self.epilogue.check_residual(op, shapes, &out)?;
        Ok(Plan {
            out,
            batch: vec![],
            m,
            n,
            k,
            sa: if self.trans_a { [1, m] } else { [k, 1] },
            sb: if self.trans_b { [1, k] } else { [n, 1] },
            a_bs: vec![],
            b_bs: vec![],
            c,
            alpha: self.alpha,
            beta: self.beta,
        })
    }
}

crate::wgsl_struct! {
    pub(crate) struct MatmulParams {
        m: u32,
        n: u32,
        k: u32,
        rank: u32,
        mb: u32,
        nb: u32,
        chunks: u32,
        total: u32,
        sam: u32,
        sak: u32,
        sbk: u32,
        sbn: u32,
        scm: u32,
        scn: u32,
        gemm_alpha: f32,
        gemm_beta: f32,
        /// the fused activation's (common/epilogue.wgsl)
        alpha: f32,
        beta: f32,
        _p: [u32; 2],
        shape: [u32; MAX_BATCH_RANK],
        a_bs: [u32; MAX_BATCH_RANK],
        b_bs: [u32; MAX_BATCH_RANK],
        c_bs: [u32; MAX_BATCH_RANK],
    }
}

const WG: u32 = 64;

/// True when C is one bias per row of a single product (C [M, 1]: a conv computed as W P,
/// `conv_im2col.rs`, or a Gemm's column C): matmul_sg's HAS_C 2.
fn c_column(plan: &Plan) -> bool {
    matches!(&plan.c, Some((bs, [1, 0])) if bs.iter().all(|&s| s == 0))
        && plan.batch.iter().product::<usize>() == 1
}

/// True when matmul_sg (`n_align` 8) or the uniform-B kernels (4) apply: one 2-D row-major B
/// for every row of a contiguous A (flattened to [rows, K]), C absent or a bias row [N] (or,
/// for matmul_sg, a bias column: `c_column`), K % 4 == 0, N % n_align == 0, alpha = beta = 1.
fn shared_b_fits(plan: &Plan, n_align: usize) -> bool {
    let (m, n, k) = (plan.m, plan.n, plan.k);
    let mut contiguous = m * k;
    let mut a_flat = true;
    for (d, &s) in plan.batch.iter().zip(&plan.a_bs).rev() {
        a_flat &= s == contiguous || *d == 1;
        contiguous *= d;
    }
    let c_row = match &plan.c {
        None => true,
        Some((bs, [sm, sn])) => *sm == 0 && *sn == 1 && bs.iter().all(|&s| s == 0),
    } || c_column(plan);
    a_flat
        && c_row
        && plan.sa == [k, 1]
        && plan.sb == [n, 1]
        && plan.b_bs.iter().all(|&s| s == 0)
        && k % 4 == 0
        && n % n_align == 0
        && plan.alpha == 1.0
        && plan.beta == 1.0
}

crate::wgsl_struct! {
    /// matmul_sg's uniform block.
    pub(crate) struct SgParams {
        rows: u32,
        k4: u32,
        n4: u32,
        /// 8-column blocks
        nb: u32,
        /// invocations (8 per subgroup)
        total: u32,
        alpha: f32,
        beta: f32,
        _p: u32,
    }
}

/// matmul_sg's HAS_C: 0 no C, 1 a bias row, 2 a bias column.
fn has_c_code(plan: &Plan) -> u32 {
    match plan.c {
        None => 0,
        Some(_) if c_column(plan) => 2,
        Some(_) => 1,
    }
}

/// The matmul_sg dispatch: 8-lane subgroups sharing B loads by broadcast. `bindings`:
/// a, b, c (or a stand-in), residual (or a stand-in), y, as prepare_plan binds them.
fn shared_b(
    ctx: &Context,
    plan: &Plan,
    [act, res]: [u32; 2],
    [act_alpha, act_beta]: [f32; 2],
    bindings: [&GpuTensor; 5],
) -> Result<Prepared> {
    let rows = plan.batch.iter().product::<usize>() * plan.m;
    // The kernel: a few rows, 1, 2 or 4 per subgroup (K over its lanes); else by N, the 2-D
    // tile (32 columns per subgroup) where a ragged last block wastes little (1.2 - 1.6x
    // sg4); else 4 vec4 columns per lane where N allows: each A vec4 feeds 16 columns, not 8
    // (25 - 30 % faster on every product of bench_kernels' token cases). A ragged last block
    // (N % 16 or N % 8 != 0) computes columns it does not store.
    let gemv_rows = matmul_gen::GEMV_ROWS.iter().copied().find(|&r| r >= rows);
    let (kernel, cols, block_rows) = if let Some(r) = gemv_rows.filter(|_| takes_gemv(plan, rows)) {
        ("gemv", 4, r)
    } else if sg2d_fits(plan.n) {
        ("sg2d", matmul_gen::SG2D_COLS, 8 * matmul_gen::ROWS)
    } else if plan.n % 16 == 0 || plan.n >= 128 {
        ("sg4", 16, 8 * matmul_gen::ROWS)
    } else {
        ("sg", 8, 8 * matmul_gen::ROWS)
    };
    let nb = plan.n.div_ceil(cols);
    // One subgroup (8 lanes) per row block (1, 2 or 4 rows, or 64: 8 x matmul_gen::ROWS, or
    // 4 row groups of 16) and column block.
    let total = (rows.div_ceil(block_rows) * nb * 8) as u32;
    let p = SgParams {
        rows: rows as u32,
        k4: (plan.k / 4) as u32,
        n4: (plan.n / 4) as u32,
        nb: nb as u32,
        total,
        alpha: act_alpha,
        beta: act_beta,
        _p: 0,
    };
    let consts = [
        ("ACT", act as f64),
        ("RES", res as f64),
        ("HAS_C", has_c_code(plan) as f64),
        ("WG", SG_WG as f64),
    ];
    let shader = match kernel {
        "gemv" => crate::ops::matmul_gemv(block_rows),
        "sg2d" => crate::ops::matmul_sg2d(),
        "sg4" => crate::ops::matmul_sg4(),
        _ => crate::ops::matmul_sg(),
    };
    let pipe = ctx.pipeline(&shader, "main", &consts)?;
    dispatch_grid(
        ctx,
        format!(
            "MatMul {kernel}{} {}x{}x{} x{rows} rows",
            if kernel == "gemv" {
                block_rows.to_string()
            } else {
                String::new()
            },
            plan.m,
            plan.n,
            plan.k
        ),
        &pipe,
        &bindings,
        &p,
        total.div_ceil(SG_WG),
    )
    .map(Prepared::one)
}

crate::wgsl_struct! {
    /// The uniform-B kernels' header (their uniform block: this, then `UB_WEIGHTS` vec4s of B).
    pub(crate) struct UbParams {
        rows: u32,
        k4: u32,
        /// vec4 columns of the whole output row
        n4: u32,
        /// column blocks (of the variant's `cols4`) in this dispatch
        nb: u32,
        /// invocations (8 per subgroup)
        total: u32,
        /// this dispatch's first vec4 column
        c0: u32,
        /// its vec4 columns (B's row length in the uniform block)
        bn4: u32,
        alpha: f32,
        beta: f32,
        /// the epilogue's residual code (`Epilogue::codes`) and whether a bias row is bound
        res: u32,
        has_c: u32,
        _p: u32,
    }
}

/// vec4 slots of B in a uniform-B kernel's block (64 KiB minus the 48-byte header).
pub(crate) const UB_WEIGHTS: usize = 4093;

/// Most dispatches (weight blocks) a uniform-B product may take; beyond, matmul_sg (48 measured
/// no better on swin-T at 224: its stage-3 products in 36 blocks each, 668 dispatches).
const UB_MAX_BLOCKS: usize = 8;

/// The uniform-B variant for a product: the widest (most columns per A load) whose column
/// block fits the uniform block at this K and pads N by at most a quarter.
fn ub_variant(k: usize, n4: usize) -> Option<matmul_gen::UbVariant> {
    // `BEVRT_MATMUL_UB=0` turns them off (A/B measurements).
    if std::env::var("BEVRT_MATMUL_UB").is_ok_and(|v| v == "0") {
        return None;
    }
    matmul_gen::UB_VARIANTS.iter().copied().find(|v| {
        let c4 = v.cols4();
        k * c4 <= UB_WEIGHTS && n4.div_ceil(c4) * c4 * 4 <= n4 * 5
    })
}

/// The uniform-B variant for K and N / 4 and its weight blocks (equal blocks of whole column
/// blocks, each within the uniform block); None where no variant fits or it takes more than
/// `UB_MAX_BLOCKS`.
fn ub_blocks(k: usize, n4: usize) -> Option<(matmul_gen::UbVariant, usize)> {
    let v = ub_variant(k, n4)?;
    let c4 = v.cols4();
    let blocks = n4.div_ceil(UB_WEIGHTS / k / c4 * c4);
    (blocks <= UB_MAX_BLOCKS).then_some((v, blocks))
}

/// The uniform-B dispatches, one per weight block of B's columns. `bindings`: a, c (or a
/// stand-in), residual (or a stand-in), y. None where no variant fits.
fn uniform_b(
    ctx: &Context,
    plan: &Plan,
    ([act, res], [act_alpha, act_beta]): ([u32; 2], [f32; 2]),
    bindings: [&GpuTensor; 4],
    b: &GpuTensor,
) -> Result<Option<Prepared>> {
    let rows = plan.batch.iter().product::<usize>() * plan.m;
    let (k, n4) = (plan.k, plan.n / 4);
    let Some((v, blocks)) = ub_blocks(k, n4) else {
        return Ok(None);
    };
    let c4 = v.cols4();
    let bn4 = n4.div_ceil(blocks).div_ceil(c4) * c4;
    let wt = ctx.download(b)?;
    let consts = [("ACT", act as f64), ("WG", SG_WG as f64)];
    let pipe = ctx.pipeline(&v.shader(), "main", &consts)?;
    let sgs = rows.div_ceil(v.sg_rows());
    let mut out = Vec::new();
    let mut c0 = 0;
    while c0 < n4 {
        let w4 = bn4.min(n4 - c0);
        let nb = w4.div_ceil(c4);
        let total = (sgs * nb * 8) as u32;
        let p = UbParams {
            rows: rows as u32,
            k4: (k / 4) as u32,
            n4: n4 as u32,
            nb: nb as u32,
            total,
            c0: c0 as u32,
            bn4: w4 as u32,
            alpha: act_alpha,
            beta: act_beta,
            res,
            has_c: plan.c.is_some() as u32,
            _p: 0,
        };
        let mut bytes = crate::ops::params_bytes(&p);
        let mut packed = vec![0f32; UB_WEIGHTS * 4];
        let cols = (4 * w4).min(plan.n - 4 * c0);
        for kr in 0..k {
            let src = &wt.data[kr * plan.n + 4 * c0..][..cols];
            packed[kr * w4 * 4..][..cols].copy_from_slice(src);
        }
        bytes.extend_from_slice(bytemuck::cast_slice(&packed));
        out.push(ctx.dispatch(
            format!(
                "MatMul {} {}x{}x{k} x{rows} rows co4 {c0}..{}",
                v.name,
                plan.m,
                plan.n,
                c0 + w4
            ),
            &pipe,
            &bindings,
            &bytes,
            crate::gpu::grid(total.div_ceil(SG_WG)),
        )?);
        c0 += w4;
    }
    Ok(Some(Prepared {
        dispatches: out,
        keep: Vec::new(),
    }))
}

/// True where matmul_sg2d takes a shared-B product of N columns: its 32-column blocks waste
/// little (N % 32 == 0 or N >= 128). `BEVRT_SG2D=0` keeps matmul_sg4 / the uniform-B kernels
/// there (A/B runs); read once.
fn sg2d_fits(n: usize) -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let on = *ON.get_or_init(|| std::env::var("BEVRT_SG2D").map_or(true, |v| v.trim() != "0"));
    on && (n % 32 == 0 || n >= 128)
}

/// True where matmul_gemv takes a shared-B product of `rows` rows: at most
/// `matmul_gen::GEMV_MAX_ROWS`. `BEVRT_GEMV=0` keeps matmul_v4 there (A/B runs); read once.
pub(crate) fn gemv_fits(rows: usize) -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let on = *ON.get_or_init(|| std::env::var("BEVRT_GEMV").map_or(true, |v| v.trim() != "0"));
    on && rows <= matmul_gen::GEMV_MAX_ROWS
}

/// True where a shared-B product of `rows` rows takes matmul_gemv: few rows and no bias column
/// (a column of fewer than 4 values is less than the vec4 the kernels bind it as).
fn takes_gemv(plan: &Plan, rows: usize) -> bool {
    gemv_fits(rows) && !c_column(plan)
}

/// Fewest rows for matmul_sg: a subgroup computes 8 x `matmul_gen::ROWS` rows, so below half
/// of that most of its lanes would compute clamped rows (convnext's 2x2-map MLPs: 4 rows);
/// matmul_v4 takes them.
const SG_MIN_ROWS: usize = 4 * matmul_gen::ROWS;

/// matmul_sg's workgroup: two subgroups (lavapipe runs a workgroup as one coroutine over
/// its 8-lane groups; small workgroups spread better over the threads, as for the convs).
const SG_WG: u32 = 16;

/// True where a constant-B product has a choice of kernels (`ConstBKernel`): it runs on the
/// subgroup kernels (not gemv), the 2-D tile fits N and a uniform-B variant fits K and N.
fn const_b_choice(ctx: &Context, plan: &Plan) -> bool {
    let rows = plan.batch.iter().product::<usize>() * plan.m;
    shared_b_fits(plan, 4)
        && ctx.has_subgroups_of_8()
        && !takes_gemv(plan, rows)
        && rows >= SG_MIN_ROWS
        && !c_column(plan)
        && sg2d_fits(plan.n)
        && ub_blocks(plan.k, plan.n / 4).is_some()
}

fn prepare_plan(
    ctx: &Context,
    op: &str,
    plan: &Plan,
    epilogue: &Epilogue,
    (const_b, force): (bool, Option<ConstBKernel>),
    inputs: &[&GpuTensor],
    outputs: &[&GpuTensor],
) -> Result<Prepared> {
    check_output(op, outputs, &plan.out)?;
    let (act, res, act_alpha, act_beta) = epilogue.codes(op)?;
    let has_c = plan.c.is_some();
    // Bound but not read without C / a residual.
    let c = if has_c { inputs[2] } else { inputs[0] };
    let r = if epilogue.residual.is_some() {
        inputs[inputs.len() - 1]
    } else {
        inputs[0]
    };
    let bindings = [inputs[0], inputs[1], c, r, outputs[0]];
    let flattened;
    let plan = if shared_b_fits(plan, 4) {
        let rows = plan.batch.iter().product::<usize>() * plan.m;
        if ctx.has_subgroups_of_8() && takes_gemv(plan, rows) {
            return shared_b(ctx, plan, [act, res], [act_alpha, act_beta], bindings);
        }
        if ctx.has_subgroups_of_8() && rows >= SG_MIN_ROWS {
            // The uniform-B kernels add a bias row only; where the 2-D tile fits it was faster
            // on every product measured on the Xeon host, one uniform block or several (the
            // shipped network's projections 0.97 - 2.10 -> 0.74 - 1.88 ms, its K = 16 ones too;
            // swin_t's stage-1 products in 3 blocks 5.6 - 6.9 -> 4.0 - 5.4 ms), so untuned they
            // keep the other widths; on the EPYC host they win, so where both apply the
            // autotune times them (`MatMul::kernel`).
            let ub_first = match force {
                Some(k) => k == ConstBKernel::UniformB,
                None => !sg2d_fits(plan.n),
            };
            if const_b && !c_column(plan) && ub_first {
                let ub = [inputs[0], c, r, outputs[0]];
                let act = ([act, res], [act_alpha, act_beta]);
                if let Some(p) = uniform_b(ctx, plan, act, ub, inputs[1])? {
                    return Ok(p);
                }
            }
            return shared_b(ctx, plan, [act, res], [act_alpha, act_beta], bindings);
        }
        // One B for every row of a contiguous A: the rows as one matrix, so a few rows split
        // over batches (a small map's tokens) still fill the vec4 kernel's blocks.
        flattened = Plan {
            batch: Vec::new(),
            m: rows,
            a_bs: Vec::new(),
            b_bs: Vec::new(),
            c: plan.c.as_ref().map(|(_, s)| (Vec::new(), *s)),
            ..plan.clone()
        };
        &flattened
    } else {
        plan
    };
    let u = |v: usize| v as u32;
    // Row-major A and B whose rows start on vec4s: the vec4-load variant.
    let v4 = plan.sa[1] == 1
        && plan.sb[1] == 1
        && plan.k % 4 == 0
        && plan.n % 4 == 0
        && plan.sa[0] % 4 == 0
        && plan.sb[0] % 4 == 0
        && plan.a_bs.iter().chain(&plan.b_bs).all(|s| s % 4 == 0);
    // 8 x 8 blocks where they fill (matmul_v4.wgsl's WIDE).
    let wide = v4 && plan.m >= 8 && plan.n % 8 == 0;
    let bs = if wide { 8 } else { 4 };
    let batches: usize = plan.batch.iter().product();
    let nb = plan.n.div_ceil(bs);
    let mut p = MatmulParams {
        m: u(plan.m),
        n: u(plan.n),
        k: u(plan.k),
        rank: u(plan.batch.len()),
        mb: u(plan.m.div_ceil(bs)),
        nb: u(nb),
        chunks: u(nb).div_ceil(WG),
        sam: u(plan.sa[0]),
        sak: u(plan.sa[1]),
        sbk: u(plan.sb[0]),
        sbn: u(plan.sb[1]),
        gemm_alpha: plan.alpha,
        gemm_beta: plan.beta,
        alpha: act_alpha,
        beta: act_beta,
        ..Default::default()
    };
    // Narrow outputs use the flat mapping (see matmul.wgsl): `total` counts invocations there.
    let flat = nb < WG as usize;
    p.total = if flat {
        u(batches) * p.mb * u(nb)
    } else {
        u(batches) * p.mb * p.chunks
    };
    let groups = if flat { p.total.div_ceil(WG) } else { p.total };
    for (i, &d) in plan.batch.iter().enumerate() {
        p.shape[i] = u(d);
        p.a_bs[i] = u(plan.a_bs[i]);
        p.b_bs[i] = u(plan.b_bs[i]);
    }
    if let Some((bs, [sm, sn])) = &plan.c {
        p.scm = u(*sm);
        p.scn = u(*sn);
        for (i, &s) in bs.iter().enumerate() {
            p.c_bs[i] = u(s);
        }
    }
    let mut consts = vec![
        ("ACT", act as f64),
        ("RES", res as f64),
        ("HAS_C", has_c as u8 as f64),
        ("WG", WG as f64),
        ("FLAT", flat as u8 as f64),
    ];
    let shader = if v4 {
        consts.push(("WIDE", wide as u8 as f64));
        shader!("matmul_v4")
    } else {
        shader!("matmul")
    };
    let pipe = ctx.pipeline(&shader, "main", &consts)?;
    let label = format!("{op} {}x{}x{} x{batches}", plan.m, plan.n, plan.k);
    dispatch_grid(ctx, label, &pipe, &bindings, &p, groups).map(Prepared::one)
}

/// The CPU twin of a plan: plain loops in f64.
fn cpu_plan(plan: &Plan, epilogue: &Epilogue, inputs: &[&Tensor]) -> Tensor {
    let (a, b) = (&inputs[0].data, &inputs[1].data);
    let c = plan.c.as_ref().map(|_| &inputs[2].data);
    let r = epilogue.residual.map(|_| &inputs[inputs.len() - 1].data);
    let batches: usize = plan.batch.iter().product();
    let mut y = Vec::with_capacity(numel(&plan.out));
    for bi in 0..batches {
        let (mut rem, mut ao, mut bo, mut co) = (bi, 0, 0, 0);
        for d in (0..plan.batch.len()).rev() {
            let ix = rem % plan.batch[d];
            rem /= plan.batch[d];
            ao += ix * plan.a_bs[d];
            bo += ix * plan.b_bs[d];
            if let Some((bs, _)) = &plan.c {
                co += ix * bs[d];
            }
        }
        for m in 0..plan.m {
            for n in 0..plan.n {
                let mut acc = 0f64;
                for k in 0..plan.k {
                    acc += a[ao + m * plan.sa[0] + k * plan.sa[1]] as f64
                        * b[bo + k * plan.sb[0] + n * plan.sb[1]] as f64;
                }
                let mut v = plan.alpha * acc as f32;
                if let (Some(cd), Some((_, [sm, sn]))) = (c, &plan.c) {
                    v += plan.beta * cd[co + m * sm + n * sn];
                }
                let i = y.len();
                y.push(epilogue.apply(v, r.map_or(0.0, |rd| rd[i])));
            }
        }
    }
    Tensor {
        shape: plan.out.clone(),
        data: y,
    }
}

/// MatMul and Gemm differ only in how they read their inputs into a [`Plan`]; from the plan on
/// (kernel choice, dispatch, CPU twin) they are one op.
macro_rules! planned_op {
    ($t:ty, $name:literal) => {
        impl Op for $t {
            fn name(&self) -> &str {
                $name
            }
            fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
                Ok(vec![self.plan(inputs)?.out])
            }
            fn prepare(
                &self,
                ctx: &Context,
                inputs: &Tensors,
                outputs: &Tensors,
            ) -> Result<Prepared> {
                let plan = self.plan(&shapes(inputs))?;
                prepare_plan(
                    ctx,
                    $name,
                    &plan,
                    &self.epilogue,
                    self.const_b_kernel(),
                    inputs,
                    outputs,
                )
            }
            fn variants(&self, ctx: &Context, inputs: &[&[usize]]) -> Option<crate::ops::Variants> {
                self.kernel_variants(ctx, inputs)
            }
            fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
                let plan = self.plan(&shapes(inputs))?;
                Ok(vec![cpu_plan(&plan, &self.epilogue, inputs)])
            }
            fn divide(&self, inputs: &[&[usize]]) -> Option<Division> {
                self.division(inputs)
            }
        }
    };
}

impl MatMul {
    fn const_b_kernel(&self) -> (bool, Option<ConstBKernel>) {
        (self.const_b, self.kernel)
    }

    /// The 2-D tile and the uniform-B kernels where a constant-B product may take either (the
    /// tile first: the op's own choice there).
    fn kernel_variants(&self, ctx: &Context, inputs: &[&[usize]]) -> Option<crate::ops::Variants> {
        if !self.const_b || self.kernel.is_some() {
            return None;
        }
        let plan = self.plan(inputs).ok()?;
        if !const_b_choice(ctx, &plan) {
            return None;
        }
        let signature = format!(
            "MatMul a{:?} b{:?} bias {} {:?}",
            inputs[0], inputs[1], self.bias, self.epilogue
        );
        let ops = [ConstBKernel::Sg2d, ConstBKernel::UniformB]
            .into_iter()
            .map(|k| {
                let op = MatMul {
                    kernel: Some(k),
                    ..self.clone()
                };
                (format!("{k:?}"), Box::new(op) as Box<dyn Op + Send + Sync>)
            })
            .collect();
        Some((signature, ops))
    }
}

impl Gemm {
    fn const_b_kernel(&self) -> (bool, Option<ConstBKernel>) {
        (false, None)
    }

    fn kernel_variants(&self, _: &Context, _: &[&[usize]]) -> Option<crate::ops::Variants> {
        None
    }
}

planned_op!(MatMul, "MatMul");
planned_op!(Gemm, "Gemm");

// ---- The graph nodes: ONNX `MatMul` (a fused bias is input 2) and `Gemm` are these ops ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::DType;

impl GraphOp for MatMul {
    crate::node_kind!("MatMul");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let (a, b) = (cx.shape(0)?, cx.shape(1)?);
        if a.is_empty() || b.is_empty() {
            return Err(cx.err("MatMul of a scalar"));
        }
        let a2 = if a.len() == 1 {
            vec![1, a[0]]
        } else {
            a.to_vec()
        };
        let b2 = if b.len() == 1 {
            vec![b[0], 1]
        } else {
            b.to_vec()
        };
        let (m, k) = (a2[a2.len() - 2], a2[a2.len() - 1]);
        let (k2, n) = (b2[b2.len() - 2], b2[b2.len() - 1]);
        if k != k2 {
            return Err(cx.err(format!("inner dims differ: {a:?} x {b:?}")));
        }
        let mut out = cx.broadcast(&a2[..a2.len() - 2], &b2[..b2.len() - 2])?;
        if a.len() > 1 {
            out.push(m);
        }
        if b.len() > 1 {
            out.push(n);
        }
        Ok(vec![(out, DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = MatMul {
            bias: cx.has(2),
            epilogue: self.epilogue,
            const_b: cx.is_const(1),
            kernel: None,
        };
        Ok(vec![Kernel::over_present(op, cx)])
    }
}

impl Gemm {
    pub fn from_onnx(n: &OnnxNode) -> Built<Gemm> {
        Ok(Gemm {
            alpha: n.attrs.float("alpha", 1.0),
            beta: n.attrs.float("beta", 1.0),
            trans_a: n.flag("transA"),
            trans_b: n.flag("transB"),
            c: false,
            epilogue: Epilogue::none(),
        })
    }
}

impl GraphOp for Gemm {
    crate::node_kind!("Gemm");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let (a, b) = (cx.shape(0)?, cx.shape(1)?);
        if a.len() != 2 || b.len() != 2 {
            return Err(cx.err(format!("A {a:?} and B {b:?} must be 2-D")));
        }
        let ((m, k), (k2, n)) = (oriented(a, self.trans_a), oriented(b, self.trans_b));
        if k != k2 {
            return Err(cx.err(format!("inner dims differ: A {a:?}, B {b:?}")));
        }
        if let Some(c) = cx.opt(2) {
            if crate::ops::node::broadcast(c.shape, &[m, n]).as_deref() != Some(&[m, n]) {
                return Err(cx.err(format!("C {:?} does not broadcast to [{m}, {n}]", c.shape)));
            }
        }
        Ok(vec![(vec![m, n], DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = Gemm {
            c: cx.has(2),
            ..self.clone()
        };
        Ok(vec![Kernel::over_present(op, cx)])
    }
}
