//! Shader modules and compute pipelines, each created once per specialization and cached.
//!
//! Shaders come composed from `gpu::wgsl` (files under `shaders/` compiled in with
//! `include_str!`, or generated; includes resolved). A shader module is compiled once per
//! shader name; with a dump folder set (`BEVRT_DUMP_SHADERS=DIR` or
//! [`Context::dump_shaders_to`]) each compiled shader's WGSL is written as `DIR/<name>.wgsl`. A specialization is the set of WGSL `override` constants
//! (kernel size, workgroup size, activation, ...); the cache key is shader name + entry point +
//! those constants, so every op that asks for the same variant shares one pipeline.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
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

pub(crate) struct PipelineCache {
    modules: Mutex<HashMap<&'static str, (Arc<wgpu::ShaderModule>, Shader)>>,
    pipelines: Mutex<HashMap<String, Arc<Pipeline>>>,
    created: AtomicUsize,
    /// Where compiled shaders' WGSL is written (None: nowhere).
    dump: Mutex<Option<PathBuf>>,
}

impl Default for PipelineCache {
    fn default() -> Self {
        PipelineCache {
            modules: Default::default(),
            pipelines: Default::default(),
            created: Default::default(),
            dump: Mutex::new(std::env::var_os("BEVRT_DUMP_SHADERS").map(PathBuf::from)),
        }
    }
}

impl PipelineCache {
    pub(crate) fn created(&self) -> usize {
        self.created.load(Ordering::Relaxed)
    }
}

/// Writes `shader`'s composed WGSL as `dir/<name>.wgsl`.
fn dump(dir: &Path, shader: &Shader) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let path = dir.join(format!("{}.wgsl", shader.name));
    std::fs::write(&path, shader.source).map_err(|e| Error::io(&path, e))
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

    /// From now on, writes the WGSL of every shader this context compiles as
    /// `dir/<name>.wgsl`, and at once those it has compiled already.
    pub fn dump_shaders_to(&self, dir: &Path) -> Result<()> {
        *lock(&self.pipelines.dump) = Some(dir.to_path_buf());
        let compiled: Vec<Shader> = lock(&self.pipelines.modules)
            .values()
            .map(|(_, s)| *s)
            .collect();
        compiled.iter().try_for_each(|s| dump(dir, s))
    }

    fn module(&self, shader: &Shader) -> Result<Arc<wgpu::ShaderModule>> {
        if let Some((m, _)) = lock(&self.pipelines.modules).get(shader.name) {
            return Ok(m.clone());
        }
        // Written before compiling, so a shader that fails to compile can be read too.
        if let Some(dir) = lock(&self.pipelines.dump).clone() {
            dump(&dir, shader)?;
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
                "compiling shader `{}` (BEVRT_DUMP_SHADERS=DIR writes its WGSL): {e}",
                shader.name
            )));
        }
        let module = Arc::new(module);
        lock(&self.pipelines.modules).insert(shader.name, (module.clone(), *shader));
        Ok(module)
    }
}
