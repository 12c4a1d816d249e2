//! The IPM baseline on the GPU: one nearest IPM warp dispatch for all cameras
//! ([`crate::ops::warp::IpmWarp`], the network's warp kernel) of a 2-channel map per camera
//! (BEV class as float, coverage 1.0), then one composite dispatch (shaders/ipm_composite.wgsl)
//! applying the half-space masks and the paste order. Everything is built once; a frame is
//! one upload, one submit and one read-back. Same result as the CPU [`IpmBaseline`] it is
//! built from, cell for cell (tests/ipm_baseline.rs).

use crate::gpu::wgsl::WgslStruct;
use crate::gpu::Shader;
use crate::gpu::{grid, Context, Dispatch};
use crate::ops::warp::{Interp, IpmWarp, Padding};
use crate::ops::{params_bytes, Op};
use crate::tensor::{DType, GpuTensor};
use crate::{Error, Result};

use super::ipm::IpmBaseline;
use super::palette::UNKNOWN;

/// ipm_composite.wgsl, composed with this module's uniform struct.
pub(crate) fn composite_shader() -> Shader {
    Shader::composed(
        "ipm_composite",
        || include_str!("../../shaders/ipm_composite.wgsl").to_string(),
        || vec![(CompositeParams::NAME, CompositeParams::wgsl())],
    )
}

crate::wgsl_struct! {
    pub(crate) struct CompositeParams {
        cells: u32,
        cams: u32,
        fill: u32,
        _pad: u32,
    }
}

pub struct GpuIpmBaseline {
    base: IpmBaseline,
    ctx: std::sync::Arc<Context>,
    /// [B, 2, Hi, Wi] class + coverage per camera.
    input: GpuTensor,
    out: GpuTensor,
    dispatches: Vec<Dispatch>,
    /// Kept alive for the dispatches.
    _keep: Vec<GpuTensor>,
    staging: Vec<f32>,
    words: Vec<u32>,
}

impl GpuIpmBaseline {
    /// Uploads the baseline's homographies and half-space masks and prepares both dispatches.
    /// All cameras must share one input size (they are warped as one batch).
    pub fn new(ctx: std::sync::Arc<Context>, base: IpmBaseline) -> Result<GpuIpmBaseline> {
        let b = base.camera_sizes.len();
        let (hi, wi) = base.camera_sizes[0];
        if let Some((k, s)) = base
            .camera_sizes
            .iter()
            .enumerate()
            .find(|(_, s)| **s != (hi, wi))
        {
            return Err(Error::invalid(
                format!("camera `{}`", base.camera_names[k]),
                format!(
                    "GPU IPM baseline needs one image size for all cameras: {}x{} vs {hi}x{wi}",
                    s.0, s.1
                ),
            ));
        }
        let (h, w) = (base.out.h, base.out.w);
        let cells = h * w;
        let hom: Vec<f32> = base.homographies.iter().flatten().copied().collect();
        let hom = ctx.upload(&crate::tensor::Tensor::new(vec![b, 3, 3], hom)?)?;
        let masks: Vec<u32> = base
            .half_space
            .iter()
            .flatten()
            .map(|&m| m as u32)
            .collect();
        let masks = ctx.upload_u32(&[b, h, w], &masks)?;
        let input = ctx.empty(&[b, 2, hi, wi], DType::F32)?;
        let warped = ctx.empty(&[b, 2, h, w], DType::F32)?;
        let out = ctx.empty(&[h, w], DType::U32)?;
        let warp = IpmWarp {
            out_h: h,
            out_w: w,
            mode: Interp::Nearest,
            padding: Padding::Zeros,
            align_corners: false,
        };
        let mut prepared = warp.prepare(&ctx, &[&input, &hom], &[&warped])?;
        let pipeline = ctx.pipeline(&composite_shader(), "main", &[])?;
        let params = CompositeParams {
            cells: cells as u32,
            cams: b as u32,
            fill: base.fill as u32,
            _pad: 0,
        };
        let composite = ctx.dispatch(
            "ipm_composite",
            &pipeline,
            &[&warped, &masks, &out],
            &params_bytes(&params),
            grid((cells as u32).div_ceil(64)),
        )?;
        prepared.dispatches.push(composite);
        let mut keep = prepared.keep;
        keep.extend([hom, masks, warped]);
        Ok(GpuIpmBaseline {
            staging: vec![0.0; b * 2 * hi * wi],
            words: vec![0; cells],
            base,
            ctx,
            input,
            out,
            dispatches: prepared.dispatches,
            _keep: keep,
        })
    }

    pub fn baseline(&self) -> &IpmBaseline {
        &self.base
    }

    /// One frame: per camera an input class map (palette indices, UNKNOWN allowed) -> BEV
    /// class map (`out`, h·w cells). Same contract as [`IpmBaseline::run`].
    pub fn run(&mut self, cameras: &[&[u8]], out: &mut [u8]) -> Result<()> {
        self.base.check(cameras, out.len())?;
        let plane = self.base.camera_sizes[0].0 * self.base.camera_sizes[0].1;
        for (k, img) in cameras.iter().enumerate() {
            let (cls, cov) = self.staging[k * 2 * plane..(k + 1) * 2 * plane].split_at_mut(plane);
            for ((c, v), &src) in cls.iter_mut().zip(cov.iter_mut()).zip(img.iter()) {
                // Unknown colours and classes outside the map cover nothing.
                match self.base.class_map.get(src as usize) {
                    Some(&m) if src != UNKNOWN => {
                        *c = m as f32;
                        *v = 1.0;
                    }
                    _ => {
                        *c = 0.0;
                        *v = 0.0;
                    }
                }
            }
        }
        self.ctx.write(&self.input, &self.staging)?;
        self.ctx.run(&self.dispatches)?;
        self.ctx.read_words(&self.out, &mut self.words)?;
        for (o, &wd) in out.iter_mut().zip(&self.words) {
            *o = wd as u8;
        }
        Ok(())
    }
}
