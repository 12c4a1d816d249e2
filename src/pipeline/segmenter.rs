//! The RGB front end of `run_bev --rgb`: a SegFormer-style segmenter (ONNX, input
//! `[1, 3, H, W]` RGB, output logits `[1, C, h, w]`) turns each camera frame into a class image
//! of the 10 input classes at the frame's own size, which the BEV pipeline then uses exactly
//! like a segmented input image (crop/resize to the network grid, one-hot, IPM baseline).
//!
//! Per frame: RGB/255 normalised with the ImageNet mean/std, resized to `H x W` (bilinear,
//! antialiased when shrinking: PIL's `BILINEAR`, what the shipped segmenter was trained with);
//! the logits resized back to the frame size (bilinear, half-pixel centres: PyTorch's
//! `interpolate(mode="bilinear", align_corners=False)`), argmax (first on ties), then the class
//! map (segmenter class -> input class).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::bev::imageio::RgbImage;
use crate::bev::palette::Palette;
use crate::session::Session;
use crate::tensor::Tensor;
use crate::{Error, Result};

pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The shipped segmenter (trained on the synthetic photo-like renders): the 256x512 one with
/// 128x256 logits, whose finer grid the BEV network needs (docs/model.md, issue 20);
/// weights/segformer_tiny.onnx is the ~4x faster, less accurate alternative.
pub fn default_segmenter() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/weights/segformer_skip_256x512.onnx"
    ))
}

/// The shipped segmenter's class map (one to one).
pub fn default_class_map() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/palettes/identity10.csv"
    ))
}

/// Segmenter class -> input class, from a CSV `segmenter_index,segmenter_class,input_index,
/// input_class` (lines starting with `#` and blank lines skipped).
#[derive(Debug, Clone, PartialEq)]
pub struct ClassMap {
    pub file: PathBuf,
    /// Input class of each segmenter class 0..C-1.
    pub map: Vec<u8>,
    /// Segmenter class names.
    pub names: Vec<String>,
}

impl ClassMap {
    pub fn load(file: &Path, input_palette: &Palette) -> Result<ClassMap> {
        let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
        Self::parse(&text, file, input_palette)
    }

    /// Every segmenter class 0..C-1 must appear exactly once; the input index must be a class
    /// of `input_palette` and its name that class's name. Errors name the file and line.
    pub fn parse(text: &str, file: &Path, input_palette: &Palette) -> Result<ClassMap> {
        let line_err = |n: usize, msg: String| Error::Config {
            file: file.to_path_buf(),
            key: format!("line {n}"),
            msg,
        };
        let mut rows: Vec<Option<(u8, String)>> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let n = i + 1;
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            if f.len() != 4 {
                return Err(line_err(
                    n,
                    format!("expected 4 fields `segmenter_index,segmenter_class,input_index,input_class`, got {} in `{line}`", f.len()),
                ));
            }
            let seg: usize = f[0].parse().map_err(|_| {
                line_err(
                    n,
                    format!("segmenter_index `{}` is not a non-negative integer", f[0]),
                )
            })?;
            if seg > 4096 {
                return Err(line_err(
                    n,
                    format!("segmenter_index {seg} is implausibly large"),
                ));
            }
            let inp: usize = f[2].parse().map_err(|_| {
                line_err(
                    n,
                    format!("input_index `{}` is not a non-negative integer", f[2]),
                )
            })?;
            let Some(name) = input_palette.class_name(inp) else {
                return Err(line_err(
                    n,
                    format!(
                        "input_index {inp} is not a class of the input palette {} (0..{})",
                        input_palette.file.display(),
                        input_palette.num_classes().saturating_sub(1)
                    ),
                ));
            };
            if !name.eq_ignore_ascii_case(f[3]) {
                return Err(line_err(
                    n,
                    format!(
                        "input_class `{}` does not match input class {inp} `{name}` of {}",
                        f[3],
                        input_palette.file.display()
                    ),
                ));
            }
            if rows.len() <= seg {
                rows.resize(seg + 1, None);
            }
            if rows[seg].is_some() {
                return Err(line_err(
                    n,
                    format!("segmenter_index {seg} is mapped twice"),
                ));
            }
            rows[seg] = Some((inp as u8, f[1].to_string()));
        }
        if rows.is_empty() {
            return Err(Error::data(file, "class map has no rows"));
        }
        let mut map = Vec::with_capacity(rows.len());
        let mut names = Vec::with_capacity(rows.len());
        for (k, r) in rows.into_iter().enumerate() {
            let Some((c, name)) = r else {
                return Err(Error::data(
                    file,
                    format!("segmenter class {k} has no row (every class 0..C-1 needs one)"),
                ));
            };
            map.push(c);
            names.push(name);
        }
        Ok(ClassMap {
            file: file.to_path_buf(),
            map,
            names,
        })
    }
}

/// Separable resampling taps for one axis: output i reads `len[i]` inputs from `start[i]`
/// with weights `w[i * max ..]`. PIL's triangle filter: half-pixel centres, support scaled by
/// the shrink factor (antialiasing), weights renormalised at the borders; when enlarging it is
/// plain half-pixel bilinear with edge clamping.
#[derive(Debug, Clone, PartialEq)]
pub struct Taps {
    pub n_in: usize,
    pub n_out: usize,
    pub start: Vec<usize>,
    pub len: Vec<usize>,
    pub max: usize,
    pub w: Vec<f32>,
}

impl Taps {
    pub fn bilinear(n_in: usize, n_out: usize) -> Taps {
        let scale = n_in as f64 / n_out as f64;
        let fs = scale.max(1.0);
        let support = fs;
        let max = (support.ceil() as usize) * 2 + 1;
        let mut t = Taps {
            n_in,
            n_out,
            start: Vec::with_capacity(n_out),
            len: Vec::with_capacity(n_out),
            max,
            w: vec![0.0; n_out * max],
        };
        for i in 0..n_out {
            let center = (i as f64 + 0.5) * scale;
            let lo = ((center - support + 0.5).floor().max(0.0)) as usize;
            let hi = ((center + support + 0.5).floor() as usize).min(n_in);
            let mut ws = Vec::with_capacity(hi.saturating_sub(lo));
            let mut sum = 0.0;
            for j in lo..hi {
                let x = ((j as f64 - center + 0.5) / fs).abs();
                let v = if x < 1.0 { 1.0 - x } else { 0.0 };
                ws.push(v);
                sum += v;
            }
            // Trim zero-weight ends so `len` stays within `max`.
            let first = ws.iter().position(|&v| v > 0.0).unwrap_or(0);
            let last = ws.iter().rposition(|&v| v > 0.0).map_or(first, |p| p + 1);
            let (lo, ws) = (lo + first, &ws[first..last.max(first)]);
            let n = ws.len().min(max);
            t.start.push(lo.min(n_in.saturating_sub(1)));
            t.len.push(n.max(1));
            if n == 0 {
                t.w[i * max] = 1.0;
            }
            for (k, v) in ws.iter().take(n).enumerate() {
                t.w[i * max + k] = if sum > 0.0 { (v / sum) as f32 } else { 0.0 };
            }
        }
        t
    }

    #[inline]
    fn of(&self, i: usize) -> (usize, &[f32]) {
        (
            self.start[i],
            &self.w[i * self.max..i * self.max + self.len[i]],
        )
    }
}

/// Per-thread buffers of [`Segmenter::segment`] (reused across frames).
pub struct SegScratch {
    input: Tensor,
    logits: Tensor,
    rows: Vec<f32>,
    taps: Vec<((usize, usize), [Taps; 4])>,
    best: Vec<f32>,
    /// Raw argmax (segmenter classes) before the class map, native size.
    pub raw: Vec<u8>,
    /// `taps` entry of the last segmented frame (for [`Segmenter::probabilities_into`]).
    last: Option<usize>,
    /// One pixel's class scores (C).
    pixel: Vec<f32>,
}

impl Default for SegScratch {
    fn default() -> Self {
        let empty = || Tensor {
            shape: Vec::new(),
            data: Vec::new(),
        };
        SegScratch {
            input: empty(),
            logits: empty(),
            rows: Vec::new(),
            taps: Vec::new(),
            best: Vec::new(),
            raw: Vec::new(),
            last: None,
            pixel: Vec::new(),
        }
    }
}

struct Model {
    session: Session,
    input: String,
    output: usize,
}

/// A loaded segmenter, shared by the decode workers: pre- and post-processing run on each
/// worker's thread, the session run itself one at a time.
pub struct Segmenter {
    pub file: PathBuf,
    /// Segmenter input size (H, W).
    pub input_size: (usize, usize),
    /// Logits size (h, w).
    pub logits_size: (usize, usize),
    /// Segmenter classes (C).
    pub classes: usize,
    pub class_map: ClassMap,
    model: Mutex<Model>,
}

impl Segmenter {
    /// Loads and compiles the model, checks its interface against the class map.
    pub fn load(file: &Path, class_map: &Path, input_palette: &Palette) -> Result<Segmenter> {
        if !file.is_file() {
            return Err(Error::data(
                file,
                "segmenter model not found (the shipped one is weights/segformer_skip_256x512.onnx; pass --segmenter FILE)",
            ));
        }
        let class_map = ClassMap::load(class_map, input_palette)?;
        let session = Session::load(file)?;
        let bad =
            |what: String, msg: String| Error::invalid(format!("{}: {what}", file.display()), msg);
        let ins = session.inputs();
        if ins.len() != 1 {
            let names: Vec<String> = ins
                .iter()
                .map(|i| format!("`{}` {:?}", i.name, i.shape))
                .collect();
            return Err(bad(
                "inputs".into(),
                format!(
                    "a segmenter takes one input [1, 3, H, W] (RGB); this model has {}: {}",
                    ins.len(),
                    names.join(", ")
                ),
            ));
        }
        let input = ins[0].name.clone();
        let (h, w) = match ins[0].shape.as_slice() {
            [1, 3, h, w] if *h > 0 && *w > 0 => (*h, *w),
            s => {
                return Err(bad(
                    format!("input `{input}`"),
                    format!("expected [1, 3, H, W] (RGB), got {s:?}"),
                ))
            }
        };
        let outs = session.outputs();
        let output = match outs.iter().position(|o| o.name == "logits") {
            Some(k) => k,
            None if outs.len() == 1 => 0,
            None => {
                let names: Vec<&str> = outs.iter().map(|o| o.name.as_str()).collect();
                return Err(bad(
                    "output `logits`".into(),
                    format!("missing, and the model has several outputs: {names:?}"),
                ));
            }
        };
        let oname = outs[output].name.clone();
        let (c, lh, lw) = match outs[output].shape.as_slice() {
            [1, c, lh, lw] if *c > 0 && *lh > 0 && *lw > 0 => (*c, *lh, *lw),
            s => {
                return Err(bad(
                    format!("output `{oname}`"),
                    format!("expected logits [1, C, h, w], got {s:?}"),
                ))
            }
        };
        if c > 256 {
            return Err(bad(
                format!("output `{oname}`"),
                format!("has {c} classes; at most 256 are supported"),
            ));
        }
        if c != class_map.map.len() {
            return Err(bad(
                format!("output `{oname}`"),
                format!(
                    "has {c} classes, the class map {} has {}",
                    class_map.file.display(),
                    class_map.map.len()
                ),
            ));
        }
        Ok(Segmenter {
            file: file.to_path_buf(),
            input_size: (h, w),
            logits_size: (lh, lw),
            classes: c,
            class_map,
            model: Mutex::new(Model {
                session,
                input,
                output,
            }),
        })
    }

    /// Segments one RGB frame into input classes at the frame's size (`out`, h·w, reused).
    pub fn segment(&self, img: &RgbImage, s: &mut SegScratch, out: &mut Vec<u8>) -> Result<()> {
        let (ih, iw) = (img.height, img.width);
        if ih == 0 || iw == 0 || img.data.len() != ih * iw * 3 {
            return Err(Error::invalid("segmenter", "image has no pixels"));
        }
        let (h, w) = self.input_size;
        let (lh, lw) = self.logits_size;
        let c = self.classes;
        let k = match s.taps.iter().position(|(sz, _)| *sz == (ih, iw)) {
            Some(k) => k,
            None => {
                s.taps.push((
                    (ih, iw),
                    [
                        Taps::bilinear(iw, w),
                        Taps::bilinear(ih, h),
                        Taps::bilinear(lw, iw),
                        Taps::bilinear(lh, ih),
                    ],
                ));
                s.taps.len() - 1
            }
        };
        s.last = None;
        let [tx, ty, ux, uy] = &s.taps[k].1;
        // Pre-processing: horizontal pass on the 8-bit rows, then vertical + normalisation.
        s.rows.clear();
        s.rows.resize(ih * w * 3, 0.0);
        for r in 0..ih {
            let src = &img.data[r * iw * 3..(r + 1) * iw * 3];
            let dst = &mut s.rows[r * w * 3..(r + 1) * w * 3];
            for x in 0..w {
                let (j0, ws) = tx.of(x);
                let mut acc = [0f32; 3];
                for (t, &wt) in ws.iter().enumerate() {
                    let p = &src[(j0 + t) * 3..(j0 + t) * 3 + 3];
                    acc[0] += wt * p[0] as f32;
                    acc[1] += wt * p[1] as f32;
                    acc[2] += wt * p[2] as f32;
                }
                dst[x * 3..x * 3 + 3].copy_from_slice(&acc);
            }
        }
        s.input.shape.clear();
        s.input.shape.extend_from_slice(&[1, 3, h, w]);
        s.input.data.clear();
        s.input.data.resize(3 * h * w, 0.0);
        for y in 0..h {
            let (r0, ws) = ty.of(y);
            for x in 0..w {
                let mut acc = [0f32; 3];
                for (t, &wt) in ws.iter().enumerate() {
                    let p = &s.rows[((r0 + t) * w + x) * 3..((r0 + t) * w + x) * 3 + 3];
                    acc[0] += wt * p[0];
                    acc[1] += wt * p[1];
                    acc[2] += wt * p[2];
                }
                for ch in 0..3 {
                    s.input.data[ch * h * w + y * w + x] =
                        (acc[ch] / 255.0 - IMAGENET_MEAN[ch]) / IMAGENET_STD[ch];
                }
            }
        }
        {
            let mut m = self
                .model
                .lock()
                .map_err(|_| Error::invalid("segmenter", "session poisoned"))?;
            let Model {
                session,
                input,
                output,
            } = &mut *m;
            session.set_input(input, &s.input)?;
            session.execute()?;
            session.read_output_into(*output, &mut s.logits)?;
        }
        if s.logits.data.len() != c * lh * lw {
            return Err(Error::shape(
                "segmenter",
                "logits",
                format!("{} values", c * lh * lw),
                format!("{}", s.logits.data.len()),
            ));
        }
        // Post-processing: logits -> frame width (per class row), then per output row the
        // vertical blend, argmax and class map.
        s.rows.clear();
        s.rows.resize(c * lh * iw, 0.0);
        for (plane, dst) in s
            .logits
            .data
            .chunks_exact(lw)
            .zip(s.rows.chunks_exact_mut(iw))
        {
            for (x, d) in dst.iter_mut().enumerate() {
                let (j0, ws) = ux.of(x);
                *d = ws
                    .iter()
                    .enumerate()
                    .map(|(t, &wt)| wt * plane[j0 + t])
                    .sum();
            }
        }
        out.clear();
        out.resize(ih * iw, 0);
        s.raw.clear();
        s.raw.resize(ih * iw, 0);
        s.best.resize(iw, 0.0);
        for y in 0..ih {
            let (r0, ws) = uy.of(y);
            let best = &mut s.best;
            let raw = &mut s.raw[y * iw..(y + 1) * iw];
            for cls in 0..c {
                for x in 0..iw {
                    let mut v = 0.0;
                    for (t, &wt) in ws.iter().enumerate() {
                        v += wt * s.rows[(cls * lh + r0 + t) * iw + x];
                    }
                    if cls == 0 || v > best[x] {
                        best[x] = v;
                        raw[x] = cls as u8;
                    }
                }
            }
            for (o, &r) in out[y * iw..(y + 1) * iw].iter_mut().zip(raw.iter()) {
                *o = self.class_map.map[r as usize];
            }
        }
        s.last = Some(k);
        Ok(())
    }

    /// After [`segment`](Self::segment) of a frame: the class probabilities at its pixels
    /// `rows` x `cols` (frame coordinates; e.g. a `CropResize`'s source rows and columns) into
    /// `out`, `in_classes` planes of `rows.len()` x `cols.len()`: the softmax over the logits
    /// `segment` resized to that pixel (so its argmax is the class `segment` gave it), summed
    /// per input class through the class map. This is what a BEV network trained on
    /// probabilities takes instead of the argmax's one-hot (`CameraInput::Probabilities`).
    /// Only the asked pixels are computed: the vertical blend of `segment`'s width-resized
    /// logits at those rows and columns.
    pub fn probabilities_into(
        &self,
        s: &mut SegScratch,
        rows: &[usize],
        cols: &[usize],
        in_classes: usize,
        out: &mut [f32],
    ) -> Result<()> {
        let Some(k) = s.last else {
            return Err(Error::invalid(
                "segmenter",
                "probabilities_into needs a frame segmented first",
            ));
        };
        let ((ih, iw), [_, _, _, uy]) = (&s.taps[k].0, &s.taps[k].1);
        let (ih, iw) = (*ih, *iw);
        let (c, lh) = (self.classes, self.logits_size.0);
        let plane = rows.len() * cols.len();
        if out.len() != in_classes * plane {
            return Err(Error::shape(
                "segmenter",
                "probabilities",
                format!("{in_classes} x {} x {} values", rows.len(), cols.len()),
                format!("{}", out.len()),
            ));
        }
        if rows.iter().any(|&r| r >= ih) || cols.iter().any(|&x| x >= iw) {
            return Err(Error::invalid(
                "segmenter",
                format!("probabilities asked outside the {iw}x{ih} (WxH) frame"),
            ));
        }
        if let Some(&m) = self
            .class_map
            .map
            .iter()
            .find(|&&m| m as usize >= in_classes)
        {
            return Err(Error::invalid(
                "segmenter",
                format!("class map names input class {m}; the network takes {in_classes}"),
            ));
        }
        out.fill(0.0);
        s.pixel.resize(c, 0.0);
        for (i, &y) in rows.iter().enumerate() {
            let (r0, ws) = uy.of(y);
            for (j, &x) in cols.iter().enumerate() {
                let mut top = f32::NEG_INFINITY;
                for (cls, v) in s.pixel.iter_mut().enumerate() {
                    *v = ws
                        .iter()
                        .enumerate()
                        .map(|(t, &wt)| wt * s.rows[(cls * lh + r0 + t) * iw + x])
                        .sum();
                    top = top.max(*v);
                }
                // Max-subtracted softmax: exp never overflows, the largest term is 1.
                let mut sum = 0.0;
                for v in s.pixel.iter_mut() {
                    *v = (*v - top).exp();
                    sum += *v;
                }
                let at = i * cols.len() + j;
                for (cls, &v) in s.pixel.iter().enumerate() {
                    out[self.class_map.map[cls] as usize * plane + at] += v / sum;
                }
            }
        }
        Ok(())
    }
}
