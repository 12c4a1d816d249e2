//! Work over the storage-binding limit. A buffer may be larger than one storage binding can
//! hold (lavapipe: 2 GiB buffers, 128 MiB bindings), so an op whose input or output is over
//! `max_storage_buffer_binding_size` runs as several pieces: each piece is a contiguous box of
//! the output, computed by the same op from the boxes of its inputs that box reads, every box
//! bound as a view ([`GpuTensor::part`]). The op says how its output divides ([`Op::divide`]);
//! this file chooses the boxes, as few as fit, with every view's offset on the adapter's
//! `min_storage_buffer_offset_alignment`. An op that cannot divide its work, or a tensor that
//! no box of the op can bring under the limit, is an error naming the op, the tensor and the
//! limit, at load time.

use std::ops::Range;

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::concat::Concat;
use crate::ops::layout::StridedCopy;
use crate::ops::{shapes, Op, Prepared, Tensors};
use crate::tensor::{numel, shape_str, GpuTensor};

/// What range of one input axis a piece of the output reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisMap {
    /// The whole axis.
    Full,
    /// The output axis's range; 0..1 where this axis is 1 and the output's is not (broadcast).
    Follow(usize),
    /// The output axis's range times `num / den` (a grouped conv's input channels).
    Scaled { axis: usize, num: usize, den: usize },
}

/// How an op's output divides: along `axis` and every output axis before it.
pub struct Division {
    /// The innermost output axis the work divides along; the axes before it divide too.
    pub axis: usize,
    /// Pieces along `axis` hold a multiple of this many indices (a conv's channel groups).
    pub granule: usize,
    /// Per input, per input axis: what a piece reads.
    pub inputs: Vec<Vec<AxisMap>>,
    /// The op computing one piece (given the piece's output box), when it is not the op itself.
    pub part: Option<PartOp>,
    /// Inputs whose box may be over the limit (still a contiguous view): the op's `prepare`
    /// divides its reading of them itself (a conv's input channels, summed piece by piece).
    pub unbounded: Vec<usize>,
    /// The op computes the same on its tensors seen as one axis (elementwise, no broadcast):
    /// pieces are then runs of elements, whatever the shape.
    pub flat: bool,
}

pub type PartOp = Box<dyn Fn(&[Range<usize>]) -> Box<dyn Op>>;

impl Division {
    /// Output axes before `upto` divide, input 0 (the output's shape) following them and read
    /// whole from there; every other input (scale, bias) read whole. The row ops: Softmax and
    /// LayerNorm over their axis, the pools over N and C.
    pub fn leading(inputs: &[&[usize]], upto: usize) -> Option<Division> {
        let x = inputs.first()?;
        let mut maps = vec![(0..x.len())
            .map(|j| {
                if j < upto {
                    AxisMap::Follow(j)
                } else {
                    AxisMap::Full
                }
            })
            .collect::<Vec<_>>()];
        maps.extend(inputs[1..].iter().map(|s| vec![AxisMap::Full; s.len()]));
        Some(Division {
            axis: upto.checked_sub(1)?,
            granule: 1,
            inputs: maps,
            part: None,
            unbounded: Vec::new(),
            flat: false,
        })
    }

    /// An elementwise op's division: its inputs broadcast to its output; flat when each input
    /// is the output's shape or a single value.
    pub fn elementwise(op: &dyn Op, inputs: &[&[usize]]) -> Option<Division> {
        let out = op.output_shapes(inputs).ok()?.into_iter().next()?;
        let mut d = Division::broadcast(inputs, out.len())?;
        d.flat = inputs.iter().all(|s| *s == out.as_slice() || numel(s) == 1);
        Some(d)
    }

    /// Inputs numpy-broadcast to the output (elementwise ops): each input axis follows the
    /// output axis it is aligned with, and the work divides anywhere.
    pub fn broadcast(inputs: &[&[usize]], out_rank: usize) -> Option<Division> {
        let inputs = inputs
            .iter()
            .map(|s| {
                let lead = out_rank.checked_sub(s.len())?;
                Some((0..s.len()).map(|j| AxisMap::Follow(lead + j)).collect())
            })
            .collect::<Option<Vec<_>>>()?;
        Some(Division {
            axis: out_rank.checked_sub(1)?,
            granule: 1,
            inputs,
            part: None,
            unbounded: Vec::new(),
            flat: false,
        })
    }
}

/// `Op::divide` of an elementwise op: `divides_elementwise!()` in its `impl Op`.
#[macro_export]
macro_rules! divides_elementwise {
    () => {
        fn divide(&self, inputs: &[&[usize]]) -> Option<$crate::ops::divide::Division> {
            $crate::ops::divide::Division::elementwise(self, inputs)
        }
    };
}

/// Prepares `op`, in pieces when one of its tensors is over the storage-binding limit.
pub fn prepare(
    ctx: &Context,
    op: &dyn Op,
    inputs: &Tensors,
    outputs: &Tensors,
) -> Result<Prepared> {
    let limit = ctx.limits.max_storage_buffer_binding_size;
    let Some((what, big)) = inputs
        .iter()
        .enumerate()
        .map(|(i, t)| (format!("input {i}"), *t))
        .chain(outputs.iter().map(|t| ("output".to_string(), *t)))
        .find(|(_, t)| t.bytes() > limit)
    else {
        return op.prepare(ctx, inputs, outputs);
    };
    let too_big = |why: &str| {
        Error::Gpu(format!(
            "{}: {what} {} is {} bytes, over the adapter's storage binding limit of {limit}, \
             and {why}",
            op.name(),
            shape_str(&big.shape),
            big.bytes()
        ))
    };
    let in_shapes = shapes(inputs);
    let div = match (outputs.len(), op.divide(&in_shapes)) {
        (1, Some(s)) if s.inputs.len() == inputs.len() => s,
        _ => return Err(too_big(&format!("{} cannot split its work", op.name()))),
    };
    if div.flat && outputs[0].shape.len() > 1 {
        let n = outputs[0].numel();
        let flat = |t: &GpuTensor| t.reshaped(vec![if t.numel() == n { n } else { 1 }]);
        let ins = inputs.iter().map(|t| flat(t)).collect::<Result<Vec<_>>>()?;
        let refs: Vec<&GpuTensor> = ins.iter().collect();
        return prepare(ctx, op, &refs, &[&flat(outputs[0])?]);
    }
    let align = u64::from(ctx.limits.min_storage_buffer_offset_alignment.max(4));
    let pieces = pieces(&div, &in_shapes, &outputs[0].shape, limit, align)
        .ok_or_else(|| too_big("no division of its work fits the limit"))?;
    // Pieces of an output that fits one binding but whose pieces would start off the
    // alignment (a small output: a reduction's [1, C, 1, 1]) are computed into tensors of
    // their own and concatenated into it.
    let out_shape = &outputs[0].shape;
    let gather = pieces
        .iter()
        .any(|p| contiguous(out_shape, p).is_none_or(|(start, _)| !aligned(start, align)));
    let mut all = Prepared::default();
    let mut gathered = Vec::new();
    for piece in &pieces {
        let mut ins = Vec::with_capacity(inputs.len());
        for (t, m) in inputs.iter().zip(&div.inputs) {
            let b = input_box(m, &t.shape, piece, &outputs[0].shape);
            match contiguous(&t.shape, &b).filter(|&(s, _)| aligned(s, align)) {
                Some((start, shape)) => ins.push(t.part(start, shape)?),
                None => {
                    // A small input's box off the alignment (a [1, C, 1, 1] scale's channels):
                    // copied out of the whole input, which fits one binding.
                    let copy = StridedCopy::Slice {
                        starts: b.iter().map(|r| r.start as i64).collect(),
                        steps: vec![1; b.len()],
                        out: b.iter().map(|r| r.len()).collect(),
                    };
                    let part =
                        ctx.empty(&b.iter().map(|r| r.len()).collect::<Vec<_>>(), t.dtype)?;
                    let p = copy.prepare(ctx, &[t], &[&part])?;
                    // Run once now too: ops read constant inputs (a conv's weights) when they
                    // are prepared, and every frame keeps the copy for inputs that change.
                    ctx.run(&p.dispatches)?;
                    all.dispatches.extend(p.dispatches);
                    all.keep.extend(p.keep);
                    all.keep.push(part.clone());
                    ins.push(part);
                }
            }
        }
        let out = match gather {
            true => {
                let t = ctx.empty(
                    &piece.iter().map(|r| r.len()).collect::<Vec<_>>(),
                    outputs[0].dtype,
                )?;
                gathered.push(t.clone());
                t
            }
            false => {
                let (start, shape) = contiguous(out_shape, piece).expect("checked by `pieces`");
                outputs[0].part(start, shape)?
            }
        };
        let refs: Vec<&GpuTensor> = ins.iter().collect();
        let p = match &div.part {
            Some(f) => f(piece).prepare(ctx, &refs, &[&out])?,
            None => op.prepare(ctx, &refs, &[&out])?,
        };
        all.dispatches.extend(p.dispatches);
        all.keep.extend(p.keep);
    }
    if gather {
        // The pieces tile the output in order: their elements, end to end, are the output's.
        let flat: Vec<GpuTensor> = gathered
            .iter()
            .map(|t| t.reshaped(vec![t.numel()]))
            .collect::<Result<_>>()?;
        let refs: Vec<&GpuTensor> = flat.iter().collect();
        let whole = outputs[0].reshaped(vec![outputs[0].numel()])?;
        let p = Concat { axis: 0 }.prepare(ctx, &refs, &[&whole])?;
        all.dispatches.extend(p.dispatches);
        all.keep.extend(p.keep);
        all.keep.extend(gathered);
    }
    Ok(all)
}

fn aligned(start: usize, align: u64) -> bool {
    (start as u64 * 4) % align == 0
}

/// The box of an input (shape `shape`, axes mapped by `map`) that the output box `piece` reads.
fn input_box(
    map: &[AxisMap],
    shape: &[usize],
    piece: &[Range<usize>],
    out: &[usize],
) -> Vec<Range<usize>> {
    map.iter()
        .zip(shape)
        .map(|(m, &dim)| match *m {
            AxisMap::Full => 0..dim,
            AxisMap::Follow(o) if dim == 1 && out[o] != 1 => 0..1,
            AxisMap::Follow(o) => piece[o].clone(),
            AxisMap::Scaled { axis, num, den } => {
                piece[axis].start * num / den..piece[axis].end * num / den
            }
        })
        .collect()
}

/// A box of a row-major tensor as (first element, shape) when its elements are contiguous:
/// every axis after the first one the box spans more than one index of is whole.
fn contiguous(shape: &[usize], b: &[Range<usize>]) -> Option<(usize, Vec<usize>)> {
    if b.len() != shape.len() || b.iter().zip(shape).any(|(r, &d)| r.end > d || r.is_empty()) {
        return None;
    }
    let first_wide = b.iter().position(|r| r.len() > 1).unwrap_or(b.len());
    if b[first_wide.min(b.len())..]
        .iter()
        .zip(&shape[first_wide.min(b.len())..])
        .skip(1)
        .any(|(r, &d)| r.len() != d)
    {
        return None;
    }
    let mut start = 0;
    for (r, &d) in b.iter().zip(shape) {
        start = start * d + r.start;
    }
    Some((start, b.iter().map(|r| r.len()).collect()))
}

/// The pieces of `out`: for the outermost axis `d <= div.axis` where it works, every index of
/// the axes before `d` one at a time and `d` in runs as long as fit, each piece's tensors within
/// `limit` bytes, contiguous, and starting on `align` bytes. None if no such division exists.
fn pieces(
    div: &Division,
    inputs: &[&[usize]],
    out: &[usize],
    limit: u64,
    align: u64,
) -> Option<Vec<Vec<Range<usize>>>> {
    for d in 0..=div.axis.min(out.len().checked_sub(1)?) {
        let unit = if d == div.axis { div.granule.max(1) } else { 1 };
        if out[d] % unit != 0 {
            continue;
        }
        // No piece of the output may be over the limit: start from the longest run that fits
        // (descending from there only to meet the alignment).
        let per_index = (numel(&out[d + 1..]).max(1) * 4) as u64;
        let fits = usize::try_from(limit / per_index).unwrap_or(usize::MAX);
        let mut len = out[d].min(fits) / unit * unit;
        while len >= unit {
            if let Some(p) = division(div, inputs, out, d, len, limit, align) {
                return Some(p);
            }
            len -= unit;
        }
    }
    None
}

/// The division of `out` along axis `d` in runs of `len`, if every view fits and aligns.
fn division(
    div: &Division,
    inputs: &[&[usize]],
    out: &[usize],
    d: usize,
    len: usize,
    limit: u64,
    align: u64,
) -> Option<Vec<Vec<Range<usize>>>> {
    let outer = numel(&out[..d]);
    let mut all = Vec::new();
    for o in 0..outer {
        // The index of each axis before d, from the flat `o`.
        let mut idx = vec![0; d];
        let mut rest = o;
        for a in (0..d).rev() {
            idx[a] = rest % out[a];
            rest /= out[a];
        }
        let mut start = 0;
        while start < out[d] {
            let end = (start + len).min(out[d]);
            let piece: Vec<Range<usize>> = (0..out.len())
                .map(|a| match a {
                    a if a < d => idx[a]..idx[a] + 1,
                    a if a == d => start..end,
                    a => 0..out[a],
                })
                .collect();
            let bytes = |shape: &[usize]| (numel(shape).max(1) * 4) as u64;
            let view = |shape: &[usize], b: &[Range<usize>], max: u64| {
                contiguous(shape, b).is_some_and(|(s, sh)| bytes(&sh) <= max && aligned(s, align))
            };
            // A view of the output, or (an output that fits whole) a piece of its own.
            let own = bytes(out) <= limit && contiguous(out, &piece).is_some();
            if !view(out, &piece, limit) && !own {
                return None;
            }
            for (k, (m, s)) in div.inputs.iter().zip(inputs).enumerate() {
                if m.len() != s.len() {
                    return None;
                }
                let b = input_box(m, s, &piece, out);
                // Bound as a view, or copied out of the whole input when that fits; an
                // unbounded input's view is the op's to divide.
                let fits = match div.unbounded.contains(&k) {
                    true => view(s, &b, u64::MAX),
                    false => view(s, &b, limit) || bytes(s) <= limit,
                };
                if !fits {
                    return None;
                }
            }
            all.push(piece);
            start = end;
        }
    }
    Some(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contiguous_boxes() {
        let s = [2, 3, 4];
        assert_eq!(
            contiguous(&s, &[1..2, 1..3, 0..4]),
            Some((16, vec![1, 2, 4]))
        );
        assert_eq!(
            contiguous(&s, &[0..2, 0..3, 0..4]),
            Some((0, vec![2, 3, 4]))
        );
        assert_eq!(
            contiguous(&s, &[1..2, 2..3, 1..3]),
            Some((21, vec![1, 1, 2]))
        );
        // Two rows of a channel but not whole rows: not contiguous.
        assert_eq!(contiguous(&s, &[0..1, 0..2, 0..2]), None);
        assert_eq!(contiguous(&s, &[0..2, 0..1, 0..4]), None);
    }

    #[test]
    fn pieces_are_the_fewest_that_fit_and_cover_the_output() {
        // [2, 8, 16] f32 = 1 KiB; a 256-byte limit: one index of axis 0, runs of 4 on axis 1.
        let out = [2, 8, 16];
        let div = Division::broadcast(&[&out, &[8, 1]], 3).unwrap();
        let p = pieces(&div, &[&out, &[8, 1]], &out, 256, 16).unwrap();
        assert_eq!(p.len(), 4);
        assert_eq!(p[1], vec![0..1, 4..8, 0..16]);
        assert_eq!(p[3], vec![1..2, 4..8, 0..16]);
        // The broadcast input's box follows the channels and stays whole on its size-1 axis.
        assert_eq!(
            input_box(&div.inputs[1], &[8, 1], &p[1], &out),
            vec![4..8, 0..1]
        );
        // A granule of 3 on axis 1 does not divide 8, and axis 0 alone is over the limit.
        let mut g = Division::broadcast(&[&out], 3).unwrap();
        g.axis = 1;
        g.granule = 3;
        assert!(pieces(&g, &[&out], &out, 256, 16).is_none());
        // Offsets on 64 bytes: runs of 4 rows (256 B) still align, an odd limit does not.
        assert_eq!(
            pieces(&div, &[&out, &[8, 1]], &out, 256, 64).unwrap().len(),
            4
        );
        assert!(pieces(&div, &[&out, &[8, 1]], &out, 64, 128).is_none());
    }
}
