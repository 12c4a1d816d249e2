//! Windowed multi-head self-attention over an NCHW map (Swin-style), in three dispatches:
//! the Q/K/V 1x1 projection (`shaders/attention_proj.wgsl`, written head-major), the fused
//! attention core (`shaders/attention.wgsl`: online softmax, the per-window score matrix never
//! reaches memory, no barriers) and the output 1x1 projection.
//!
//! Semantics, for x [N, C, H, W], window `w`, shift `s`, `heads` (d = C / heads):
//! - tokens are pixels; q, k, v = W_qkv x + b_qkv (rows 0..C are Q, C..2C K, 2C..3C V, head
//!   `h` owning rows h d .. (h + 1) d of each: torch's / Swin's `qkv` order);
//! - the map is padded at the bottom/right to multiples of `w`; padding happens *after* the
//!   projections and padded tokens are masked out as keys (they are not zero-valued tokens
//!   that soak up attention weight), and their outputs are dropped (the crop);
//! - with a shift, the padded map is rolled by (-s, -s) before the window partition and back
//!   by (+s, +s) afterwards (torch.roll); as in torchvision's Swin, an axis whose padded size
//!   equals the window is not shifted. With `swin_mask`, keys from a different Swin region
//!   (the wrapped-around strips) are masked as in Swin's shifted-window attention mask;
//!   without it, wrapped tokens attend to each other freely;
//! - per window and head: softmax(q k^T / sqrt(d)) v; then y = W_out o + b_out.
//!
//! Kernel layout: q/k/v live head-major as [N, 3, heads, H*W, D4] (D rounded up to a multiple
//! of 4, the extra dims zero) so the core reads vec4s. The core runs one workgroup per
//! (batch, head, window, 32-dim output chunk) and one invocation per query of the window
//! (w * w invocations: `prepare` rejects windows over the adapter's per-workgroup limit, 32 on
//! lavapipe); the key walk depends only on the workgroup, so key loads are uniform and no branch
//! in the loop diverges (the Swin mask is a select). The two intermediates are allocated once
//! in `prepare` and kept in `Prepared.keep`.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::{dispatch_grid, expect_inputs, non_empty, shapes, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{dims4, numel, shape_str, DType, GpuTensor, Tensor};

/// Output rows and pixels one projection workgroup covers (8 rows x 64 invocations x 8 pixels).
const PROJ_ROWS: usize = 8;
const PROJ_PIXELS: usize = 512;
/// Output vec4s of one core workgroup (the shader's accumulator array).
const CHUNK4: usize = 8;
/// vec4s of q the core keeps in registers.
const Q_REGS4: usize = 8;

/// Inputs: `x` [N, C, H, W], `w_qkv` [3C, C] (or [3C, C, 1, 1]), `b_qkv` [3C], `w_out` [C, C]
/// (or [C, C, 1, 1]), `b_out` [C]. Output [N, C, H, W].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowAttention {
    /// Window side `w` (windows are w x w tokens).
    pub window: usize,
    /// Cyclic shift `s` (0 <= s < w); 0 for regular windows.
    pub shift: usize,
    pub heads: usize,
    /// Apply Swin's shifted-window mask (only matters when a shift is in effect).
    pub swin_mask: bool,
}

impl WindowAttention {
    /// Swin semantics: mask on.
    pub fn new(window: usize, shift: usize, heads: usize) -> WindowAttention {
        WindowAttention {
            window,
            shift,
            heads,
            swin_mask: true,
        }
    }

    /// Padded size and the effective shift along an axis of length `len`.
    fn axis(&self, len: usize) -> (usize, usize) {
        let padded = len.div_ceil(self.window) * self.window;
        (padded, if padded <= self.window { 0 } else { self.shift })
    }
}

fn matrix(shape: &[usize]) -> Option<(usize, usize)> {
    match shape {
        [r, c] | [r, c, 1, 1] => Some((*r, *c)),
        _ => None,
    }
}

crate::wgsl_struct! {
    pub(crate) struct ProjParams {
        n: u32,
        cin: u32,
        rows: u32,
        hw: u32,
        heads: u32,
        d: u32,
        d4: u32,
        oblocks: u32,
        pchunks: u32,
        groups: u32,
        _pad: [u32; 2],
    }
}

crate::wgsl_struct! {
    pub(crate) struct CoreParams {
        n: u32,
        heads: u32,
        h: u32,
        w: u32,
        hp: u32,
        wp: u32,
        sh: u32,
        sw: u32,
        chunks: u32,
        scale: f32,
        groups: u32,
        _pad: u32,
    }
}

impl Op for WindowAttention {
    crate::op_name!("WindowAttention");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let op = "WindowAttention";
        expect_inputs(op, inputs.len(), 5, 5)?;
        let [n, c, h, w] = dims4(inputs[0], op, "x")?;
        non_empty(op, "x", inputs[0])?;
        if self.window == 0 {
            return Err(Error::invalid(op, "window size must be at least 1"));
        }
        if self.shift >= self.window {
            return Err(Error::invalid(
                op,
                format!(
                    "shift {} must be smaller than the window {}",
                    self.shift, self.window
                ),
            ));
        }
        if self.heads == 0 || c % self.heads != 0 {
            return Err(Error::invalid(
                op,
                format!("{} heads do not divide the {c} channels of `x`", self.heads),
            ));
        }
        if matrix(inputs[1]) != Some((3 * c, c)) {
            return Err(Error::shape(
                op,
                "w_qkv",
                format!("[{}, {c}]", 3 * c),
                shape_str(inputs[1]),
            ));
        }
        if inputs[2] != [3 * c] {
            return Err(Error::shape(
                op,
                "b_qkv",
                format!("[{}]", 3 * c),
                shape_str(inputs[2]),
            ));
        }
        if matrix(inputs[3]) != Some((c, c)) {
            return Err(Error::shape(
                op,
                "w_out",
                format!("[{c}, {c}]"),
                shape_str(inputs[3]),
            ));
        }
        if inputs[4] != [c] {
            return Err(Error::shape(
                op,
                "b_out",
                format!("[{c}]"),
                shape_str(inputs[4]),
            ));
        }
        if numel(&[n, 3 * c, h, w]) > u32::MAX as usize {
            return Err(Error::shape(
                op,
                "x",
                "fewer than 2^32 / 3 elements",
                shape_str(inputs[0]),
            ));
        }
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&shapes(inputs))?;
        let [n, c, h, w] = dims4(&inputs[0].shape, "WindowAttention", "x")?;
        let (hw, d) = (h * w, c / self.heads);
        let ((hp, sh), (wp, sw)) = (self.axis(h), self.axis(w));
        let d4 = d.div_ceil(4) * 4;
        let n4 = d4 / 4;
        let qkv = ctx.empty(&[n, 3, self.heads, hw, d4], DType::F32)?;
        let attn = ctx.empty(&[n, c, h, w], DType::F32)?;
        let mut prepared = Prepared::default();

        // Projections: `rows` output rows (padded head-major rows for the q/k/v layout).
        let project = |label: &str,
                       layout: u32,
                       rows: usize,
                       bufs: [&GpuTensor; 4]|
         -> Result<crate::gpu::Dispatch> {
            let pipe = ctx.pipeline(
                &shader!("attention_proj"),
                "main",
                &[("LAYOUT", layout as f64)],
            )?;
            let (oblocks, pchunks) = (rows.div_ceil(PROJ_ROWS), hw.div_ceil(PROJ_PIXELS));
            let params = ProjParams {
                n: n as u32,
                cin: c as u32,
                rows: rows as u32,
                hw: hw as u32,
                heads: self.heads as u32,
                d: d as u32,
                d4: d4 as u32,
                oblocks: oblocks as u32,
                pchunks: pchunks as u32,
                groups: (n * oblocks * pchunks) as u32,
                _pad: [0; 2],
            };
            dispatch_grid(ctx, label, &pipe, &bufs, &params, params.groups)
        };
        let rows = 3 * self.heads * d4;
        prepared.dispatches.push(project(
            "WindowAttention qkv",
            1,
            rows,
            [inputs[0], inputs[1], inputs[2], &qkv],
        )?);

        let invocations = self.window * self.window;
        let limit = ctx
            .limits
            .max_compute_invocations_per_workgroup
            .min(ctx.limits.max_compute_workgroup_size_x) as usize;
        if invocations > limit {
            return Err(Error::invalid(
                "WindowAttention",
                format!(
                    "window {} needs {invocations} invocations per workgroup, over the adapter's limit of {limit}",
                    self.window
                ),
            ));
        }
        let chunks = n4.div_ceil(CHUNK4);
        let consts = [
            ("D", d as f64),
            ("N4", n4 as f64),
            ("QN", n4.min(Q_REGS4) as f64),
            ("CH", n4.min(CHUNK4) as f64),
            ("WS", self.window as f64),
            ("MASK", (self.swin_mask && (sh > 0 || sw > 0)) as u32 as f64),
        ];
        let core = ctx.pipeline(&shader!("attention"), "main", &consts)?;
        let cp = CoreParams {
            n: n as u32,
            heads: self.heads as u32,
            h: h as u32,
            w: w as u32,
            hp: hp as u32,
            wp: wp as u32,
            sh: sh as u32,
            sw: sw as u32,
            chunks: chunks as u32,
            scale: 1.0 / (d as f32).sqrt(),
            groups: (n * self.heads * (hp / self.window) * (wp / self.window) * chunks) as u32,
            _pad: 0,
        };
        let d2 = dispatch_grid(
            ctx,
            "WindowAttention core",
            &core,
            &[&qkv, &attn],
            &cp,
            cp.groups,
        )?;
        prepared.dispatches.push(d2);

        prepared.dispatches.push(project(
            "WindowAttention out",
            0,
            c,
            [&attn, inputs[3], inputs[4], outputs[0]],
        )?);
        prepared.keep = vec![qkv, attn];
        Ok(prepared)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        self.output_shapes(&shapes(inputs))?;
        let x = inputs[0];
        let [n, c, h, w] = x.dims4("WindowAttention", "x")?;
        let (hw, d, ws) = (h * w, c / self.heads, self.window);
        let ((hp, sh), (wp, sw)) = (self.axis(h), self.axis(w));
        let project = |src: &[f64], wt: &[f32], b: &[f32], cout: usize| -> Vec<f64> {
            let mut y = vec![0f64; n * cout * hw];
            for b_ in 0..n {
                for o in 0..cout {
                    for p in 0..hw {
                        let mut s = b[o] as f64;
                        for ci in 0..c {
                            s += wt[o * c + ci] as f64 * src[(b_ * c + ci) * hw + p];
                        }
                        y[(b_ * cout + o) * hw + p] = s;
                    }
                }
            }
            y
        };
        let xs: Vec<f64> = x.data.iter().map(|&v| v as f64).collect();
        let qkv = project(&xs, &inputs[1].data, &inputs[2].data, 3 * c);

        // Swin's mask labels over the padded map, built from its slices as torchvision does.
        let slices = |size: usize, s: usize| {
            let cut = if s == 0 { 0 } else { size - s };
            [(0, size - ws), (size - ws, cut), (cut, size)]
        };
        let mut labels = vec![0usize; hp * wp];
        let mut cnt = 0;
        for (h0, h1) in slices(hp, sh) {
            for (w0, w1) in slices(wp, sw) {
                for r in h0..h1.max(h0) {
                    for col in w0..w1.max(w0) {
                        labels[r * wp + col] = cnt;
                    }
                }
                cnt += 1;
            }
        }
        let masked = self.swin_mask && (sh > 0 || sw > 0);
        // rolled position -> original token (None for padding)
        let source = |rr: usize, rc: usize| {
            let (r, col) = ((rr + sh) % hp, (rc + sw) % wp);
            (r < h && col < w).then_some(r * w + col)
        };

        let mut attn = vec![0f64; n * c * hw];
        let scale = 1.0 / (d as f64).sqrt();
        for b in 0..n {
            for head in 0..self.heads {
                let at = |which: usize, tok: usize, j: usize| {
                    qkv[(b * 3 * c + which * c + head * d + j) * hw + tok]
                };
                for wr in (0..hp).step_by(ws) {
                    for wc in (0..wp).step_by(ws) {
                        let cells: Vec<(usize, usize)> =
                            (0..ws * ws).map(|k| (wr + k / ws, wc + k % ws)).collect();
                        for &(qr, qc) in &cells {
                            let Some(qt) = source(qr, qc) else { continue };
                            let keys: Vec<usize> = cells
                                .iter()
                                .filter(|&&(kr, kc)| {
                                    !masked || labels[kr * wp + kc] == labels[qr * wp + qc]
                                })
                                .filter_map(|&(kr, kc)| source(kr, kc))
                                .collect();
                            let scores: Vec<f64> = keys
                                .iter()
                                .map(|&kt| {
                                    (0..d).map(|j| at(0, qt, j) * at(1, kt, j)).sum::<f64>() * scale
                                })
                                .collect();
                            let mx = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                            let e: Vec<f64> = scores.iter().map(|s| (s - mx).exp()).collect();
                            let sum: f64 = e.iter().sum();
                            for j in 0..d {
                                let v: f64 =
                                    keys.iter().zip(&e).map(|(&kt, ek)| ek * at(2, kt, j)).sum();
                                attn[(b * c + head * d + j) * hw + qt] = v / sum;
                            }
                        }
                    }
                }
            }
        }
        let y = project(&attn, &inputs[3].data, &inputs[4].data, c);
        Ok(vec![Tensor {
            shape: x.shape.clone(),
            data: y.iter().map(|&v| v as f32).collect(),
        }])
    }
}
