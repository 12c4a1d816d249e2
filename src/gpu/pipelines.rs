//! Shader modules and compute pipelines, each created once per specialization and cached.
//!
//! Shaders are files under `shaders/`, compiled into the binary with `include_str!` (see the
//! [`shader!`](crate::shader) macro). A specialization is the set of WGSL `override` constants
//! (kernel size, workgroup size, activation, ...); the cache key is shader name + entry point +
//! those constants, so every op that asks for the same variant shares one pipeline.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::gpu::{Context, Shader};

/// A compiled compute pipeline and the bind group layout derived from it (once).
pub struct Pipeline {
    pub key: String,
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

#[derive(Default)]
pub(crate) struct PipelineCache {
    modules: Mutex<HashMap<&'static str, Arc<wgpu::ShaderModule>>>,
    pipelines: Mutex<HashMap<String, Arc<Pipeline>>>,
    created: AtomicUsize,
}

impl PipelineCache {
    pub(crate) fn created(&self) -> usize {
        self.created.load(Ordering::Relaxed)
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding the lock leaves a cache that is still consistent (insert-only).
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Context {
    /// The pipeline for `shader`'s `entry` with the given override constants; compiled on first
    /// use, then shared. Constants are matched by their WGSL identifier.
    pub fn pipeline(
        &self,
        shader: &Shader,
        entry: &str,
        constants: &[(&str, f64)],
    ) -> Result<Arc<Pipeline>> {
        let mut key = format!("{}::{}", shader.name, entry);
        for (k, v) in constants {
            key.push_str(&format!(" {k}={v}"));
        }
        if let Some(p) = lock(&self.pipelines.pipelines).get(&key) {
            return Ok(p.clone());
        }
        let module = self.module(shader)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&key),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("creating pipeline `{key}`: {e}")));
        }
        let layout = pipeline.get_bind_group_layout(0);
        let p = Arc::new(Pipeline {
            key: key.clone(),
            pipeline,
            layout,
        });
        self.pipelines.created.fetch_add(1, Ordering::Relaxed);
        lock(&self.pipelines.pipelines).insert(key, p.clone());
        Ok(p)
    }

    fn module(&self, shader: &Shader) -> Result<Arc<wgpu::ShaderModule>> {
        if let Some(m) = lock(&self.pipelines.modules).get(shader.name) {
            return Ok(m.clone());
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(shader.name),
                source: wgpu::ShaderSource::Wgsl(shader.source.into()),
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!(
                "compiling shaders/{}.wgsl: {e}",
                shader.name
            )));
        }
        let module = Arc::new(module);
        lock(&self.pipelines.modules).insert(shader.name, module.clone());
        Ok(module)
    }
}
