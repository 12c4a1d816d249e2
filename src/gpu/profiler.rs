//! GPU time from timestamp queries: per dispatch (each in its own compute pass, timestamps at
//! pass begin and end: needs only TIMESTAMP_QUERY) or for a whole run (one pass).

use crate::error::{Error, Result};
use crate::gpu::{Context, Dispatch};

/// Query set and buffers for up to `capacity` timed dispatches; made once, reused every frame.
pub struct Profiler {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    capacity: u32,
    /// Nanoseconds per timestamp tick.
    period_ns: f64,
}

impl Profiler {
    pub fn new(ctx: &Context, capacity: usize) -> Result<Profiler> {
        if !ctx.has_timestamps() {
            return Err(Error::Gpu(format!(
                "adapter `{}` has no TIMESTAMP_QUERY feature",
                ctx.info.name
            )));
        }
        let capacity = capacity.max(1) as u32;
        let count = capacity * 2;
        let bytes = count as u64 * 8;
        Ok(Profiler {
            queries: ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("bevrt profiler"),
                ty: wgpu::QueryType::Timestamp,
                count,
            }),
            resolve: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: bytes,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            readback: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps readback"),
                size: bytes,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            capacity,
            period_ns: ctx.queue.get_timestamp_period() as f64,
        })
    }

    fn read(&self, ctx: &Context, count: u32) -> Result<Vec<u64>> {
        let bytes = count as u64 * 8;
        ctx.read_mapped(&self.readback, bytes, "timestamp read-back", |view| {
            bytemuck::cast_slice::<u8, u64>(view).to_vec()
        })
    }

    fn ms(&self, begin: u64, end: u64) -> f64 {
        end.saturating_sub(begin) as f64 * self.period_ns / 1e6
    }
}

impl Context {
    /// Runs every dispatch in its own timed pass; returns (label, GPU ms) per dispatch.
    pub fn run_profiled(
        &self,
        dispatches: &[Dispatch],
        prof: &Profiler,
    ) -> Result<Vec<(String, f64)>> {
        if dispatches.len() as u32 > prof.capacity {
            return Err(Error::invalid(
                "profiler",
                format!(
                    "{} dispatches, capacity {}",
                    dispatches.len(),
                    prof.capacity
                ),
            ));
        }
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("profiled run"),
            });
        for (i, d) in dispatches.iter().enumerate() {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(&d.label),
                timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                    query_set: &prof.queries,
                    beginning_of_pass_write_index: Some(2 * i as u32),
                    end_of_pass_write_index: Some(2 * i as u32 + 1),
                }),
            });
            pass.set_pipeline(&d.pipeline.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
        }
        let count = 2 * dispatches.len().max(1) as u32;
        enc.resolve_query_set(&prof.queries, 0..count, &prof.resolve, 0);
        enc.copy_buffer_to_buffer(&prof.resolve, 0, &prof.readback, 0, count as u64 * 8);
        self.queue.submit([enc.finish()]);
        let ticks = prof.read(self, count)?;
        Ok(dispatches
            .iter()
            .enumerate()
            .map(|(i, d)| (d.label.clone(), prof.ms(ticks[2 * i], ticks[2 * i + 1])))
            .collect())
    }

    /// Runs the dispatches in one timed pass (as `run` does) and returns its GPU time in ms.
    pub fn run_timed(&self, dispatches: &[Dispatch], prof: &Profiler) -> Result<f64> {
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("timed run"),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("bevrt timed"),
                timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                    query_set: &prof.queries,
                    beginning_of_pass_write_index: Some(0),
                    end_of_pass_write_index: Some(1),
                }),
            });
            for d in dispatches {
                pass.set_pipeline(&d.pipeline.pipeline);
                pass.set_bind_group(0, &d.bind_group, &[]);
                pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
            }
        }
        enc.resolve_query_set(&prof.queries, 0..2, &prof.resolve, 0);
        enc.copy_buffer_to_buffer(&prof.resolve, 0, &prof.readback, 0, 16);
        self.queue.submit([enc.finish()]);
        let t = prof.read(self, 2)?;
        Ok(prof.ms(t[0], t[1]))
    }
}
