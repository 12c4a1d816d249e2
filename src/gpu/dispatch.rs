//! A prepared dispatch (pipeline + bind group + grid) and the one-pass, one-submit runner.
//!
//! Ops build their `Dispatch`es once (bind groups and parameter uniforms included); a run only
//! records them into one command encoder and submits it, so a steady-state frame creates no GPU
//! objects. Convention for every shader: storage buffers at bindings 0..n in the order the op
//! passes them, then (when the op has parameters) a uniform at binding n.

use std::sync::Arc;

use wgpu::util::DeviceExt;

use crate::error::{Error, Result};
use crate::gpu::{Context, Pipeline};
use crate::tensor::GpuTensor;

/// The most workgroups along one grid dimension (WebGPU's guaranteed minimum).
pub const MAX_GROUPS_PER_DIM: u32 = 65535;

pub struct Dispatch {
    pub label: String,
    pub pipeline: Arc<Pipeline>,
    pub bind_group: wgpu::BindGroup,
    pub workgroups: [u32; 3],
    /// Keeps the parameter uniform alive as long as the bind group that uses it.
    _params: Option<wgpu::Buffer>,
}

/// A grid of `groups` workgroups folded into (x, y) so that no dimension exceeds the limit.
/// Shaders recover the linear workgroup index as `wid.x + wid.y * nwg.x`
/// (`@builtin(workgroup_id)`, `@builtin(num_workgroups)`) and must skip indices >= `groups`.
pub fn grid(groups: u32) -> [u32; 3] {
    let groups = groups.max(1);
    if groups <= MAX_GROUPS_PER_DIM {
        [groups, 1, 1]
    } else {
        let y = groups.div_ceil(MAX_GROUPS_PER_DIM);
        [groups.div_ceil(y), y, 1]
    }
}

impl Context {
    /// Prepares a dispatch: `buffers` bind to 0..n, `params` (any bytes; padded to 16) to n.
    pub fn dispatch(
        &self,
        label: impl Into<String>,
        pipeline: &Arc<Pipeline>,
        buffers: &[&GpuTensor],
        params: &[u8],
        workgroups: [u32; 3],
    ) -> Result<Dispatch> {
        let label = label.into();
        let max = self.limits.max_storage_buffer_binding_size;
        for (i, b) in buffers.iter().enumerate() {
            if b.bytes() > max {
                return Err(Error::Gpu(format!(
                    "{label}: binding {i} is {} bytes, over the adapter's storage binding limit of {max}",
                    b.bytes()
                )));
            }
        }
        if workgroups
            .iter()
            .any(|&g| g > self.limits.max_compute_workgroups_per_dimension)
        {
            return Err(Error::Gpu(format!(
                "{label}: grid {workgroups:?} exceeds the adapter limit"
            )));
        }
        let params_buf = (!params.is_empty()).then(|| {
            let mut bytes = params.to_vec();
            bytes.resize(bytes.len().div_ceil(16) * 16, 0);
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(&label),
                    contents: &bytes,
                    usage: wgpu::BufferUsages::UNIFORM,
                })
        });
        let mut entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.binding(),
            })
            .collect();
        if let Some(p) = &params_buf {
            entries.push(wgpu::BindGroupEntry {
                binding: buffers.len() as u32,
                resource: p.as_entire_binding(),
            });
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&label),
            layout: &pipeline.layout,
            entries: &entries,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!(
                "{label}: bind group for `{}`: {e}",
                pipeline.key
            )));
        }
        Ok(Dispatch {
            label,
            pipeline: pipeline.clone(),
            bind_group,
            workgroups,
            _params: params_buf,
        })
    }

    /// Records dispatches into one compute pass of `encoder`.
    pub fn encode<'a>(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        dispatches: impl IntoIterator<Item = &'a Dispatch>,
    ) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("bevrt"),
            timestamp_writes: None,
        });
        for d in dispatches {
            pass.set_pipeline(&d.pipeline.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
        }
    }

    /// Runs dispatches in order: one encoder, one pass, one submit; waits for completion.
    pub fn run<'a>(&self, dispatches: impl IntoIterator<Item = &'a Dispatch>) -> Result<()> {
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("bevrt run"),
            });
        self.encode(&mut encoder, dispatches);
        self.queue.submit([encoder.finish()]);
        self.wait()
    }
}
