//! The window attributes shared by Conv, ConvTranspose and the pools (kernel, strides, pads,
//! dilations, auto_pad), read from ONNX and resolved against the input's spatial shape.

use crate::error::Result;
use crate::ops::node::{NodeCx, OnnxNode};

/// ONNX `auto_pad`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutoPad {
    NotSet,
    SameUpper,
    SameLower,
    Valid,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    pub kernel_shape: Vec<usize>,
    pub strides: Vec<usize>,
    /// ONNX order: all begins, then all ends.
    pub pads: Vec<usize>,
    pub dilations: Vec<usize>,
    pub auto_pad: AutoPad,
}

fn ceil_div(a: i64, b: i64) -> i64 {
    (a + b - 1).div_euclid(b)
}

fn fill(v: &mut Vec<usize>, n: usize, d: usize) {
    if v.is_empty() {
        *v = vec![d; n];
    }
}

impl Window {
    pub fn from_onnx(n: &OnnxNode) -> Window {
        let auto_pad = match n.attrs.string("auto_pad").as_deref() {
            None | Some("NOTSET") => AutoPad::NotSet,
            Some("SAME_UPPER") => AutoPad::SameUpper,
            Some("SAME_LOWER") => AutoPad::SameLower,
            Some("VALID") => AutoPad::Valid,
            Some(o) => {
                n.unsupported(format!("auto_pad `{o}`"));
                AutoPad::NotSet
            }
        };
        Window {
            kernel_shape: n.sizes("kernel_shape"),
            strides: n.sizes("strides"),
            pads: n.sizes("pads"),
            dilations: n.sizes("dilations"),
            auto_pad,
        }
    }

    /// Fills defaults and resolves auto_pad into explicit pads. `kernel` is the kernel's spatial
    /// shape when the op has weights.
    pub fn resolve(
        &mut self,
        cx: &NodeCx,
        spatial: &[usize],
        kernel: Option<&[usize]>,
        transpose: bool,
    ) -> Result<()> {
        let w = self;
        let n = spatial.len();
        if w.kernel_shape.is_empty() {
            match kernel {
                Some(k) => w.kernel_shape = k.to_vec(),
                None => return Err(cx.err("kernel_shape is required")),
            }
        }
        fill(&mut w.strides, n, 1);
        fill(&mut w.dilations, n, 1);
        fill(&mut w.pads, 2 * n, 0);
        if w.kernel_shape.len() != n
            || w.strides.len() != n
            || w.dilations.len() != n
            || w.pads.len() != 2 * n
        {
            return Err(cx.err(format!(
                "kernel_shape {:?} / strides {:?} / dilations {:?} / pads {:?} do not fit {} spatial dims",
                w.kernel_shape, w.strides, w.dilations, w.pads, n
            )));
        }
        if w.strides
            .iter()
            .chain(&w.dilations)
            .chain(&w.kernel_shape)
            .any(|&s| s == 0)
        {
            return Err(cx.err("kernel_shape, strides and dilations must be positive"));
        }
        if !transpose && w.same() {
            for i in 0..n {
                let out = ceil_div(spatial[i] as i64, w.strides[i] as i64);
                let total = ((out - 1) * w.strides[i] as i64 + w.extent(i) as i64
                    - spatial[i] as i64)
                    .max(0) as usize;
                let small = total / 2;
                let (b, e) = if w.auto_pad == AutoPad::SameUpper {
                    (small, total - small)
                } else {
                    (total - small, small)
                };
                w.pads[i] = b;
                w.pads[i + n] = e;
            }
        } else if w.auto_pad == AutoPad::Valid {
            w.pads = vec![0; 2 * n];
        }
        Ok(())
    }

    pub fn same(&self) -> bool {
        matches!(self.auto_pad, AutoPad::SameUpper | AutoPad::SameLower)
    }

    /// The dilated kernel extent on spatial dim `i`.
    pub fn extent(&self, i: usize) -> usize {
        (self.kernel_shape[i] - 1) * self.dilations[i] + 1
    }

    /// Pooling output size per spatial dim (floor or ceil mode).
    pub fn pool_out(&self, cx: &NodeCx, spatial: &[usize], ceil_mode: bool) -> Result<Vec<usize>> {
        let w = self;
        let n = spatial.len();
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let ek = w.extent(i) as i64;
            let padded = spatial[i] as i64 + (w.pads[i] + w.pads[i + n]) as i64;
            let s = w.strides[i] as i64;
            if padded < ek {
                return Err(cx.err(format!(
                    "kernel extent {ek} is larger than the padded input ({padded}) on spatial dim {i}"
                )));
            }
            let o = if w.same() {
                ceil_div(spatial[i] as i64, s)
            } else if ceil_mode {
                let mut o = ceil_div(padded - ek, s) + 1;
                // The last window must start inside the input or its begin padding.
                if (o - 1) * s >= spatial[i] as i64 + w.pads[i] as i64 {
                    o -= 1;
                }
                o
            } else {
                (padded - ek) / s + 1
            };
            out.push(o.max(0) as usize);
        }
        Ok(out)
    }

    /// (pads [top, left, bottom, right], strides, dilations) of a 2-D op; a 1-D window runs as a
    /// 2-D one of height 1.
    pub fn as_2d(&self) -> ([usize; 4], [usize; 2], [usize; 2]) {
        let w = self;
        if w.strides.len() == 2 {
            (
                [w.pads[0], w.pads[1], w.pads[2], w.pads[3]],
                [w.strides[0], w.strides[1]],
                [w.dilations[0], w.dilations[1]],
            )
        } else {
            (
                [0, w.pads[0], 0, w.pads[1]],
                [1, w.strides[0]],
                [1, w.dilations[0]],
            )
        }
    }
}
