//! Shader modules and compute pipelines, each created once per specialization and cached.
//!
//! Shaders come composed from `gpu::wgsl` (files under `shaders/` compiled in with
//! `include_str!`, or generated; includes resolved). A shader module is compiled once per
//! shader name; with a dump folder set (`BEVRT_DUMP_SHADERS=DIR` or
//! [`Context::dump_shaders_to`]) each compiled shader's WGSL is written as `DIR/<name>.wgsl`. A specialization is the set of WGSL `override` constants
//! (kernel size, workgroup size, activation, ...); the cache key is shader name + entry point +
//! those constants, so every op that asks for the same variant shares one pipeline.
//!
//! Pipelines may be requested from several threads at once (the plan prepares autotune
//! candidates in parallel): the cache stays insert-only, the first pipeline stored under a key
//! is the one every caller gets, and `created` counts stored pipelines only.
//!
//! Where the device has `Features::PIPELINE_CACHE` (Vulkan), every pipeline is created through
//! one `wgpu::PipelineCache` whose data is read at context creation from the cache folder of
//! the autotune (`gpu::autotune::cache_path`'s folder, file named by
//! `wgpu::util::pipeline_cache_key`: vendor and device) and written back by
//! [`Context::save_pipeline_cache`] after a load that created pipelines. Data the driver
//! rejects is dropped (an empty cache); `BEVRT_PIPELINE_CACHE=0` turns it off.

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
    /// The driver's pipeline cache and the file it persists to (where the device has one).
    driver: Option<(wgpu::PipelineCache, PathBuf)>,
    /// Pipelines created since the driver cache was last saved.
    unsaved: AtomicUsize,
}

impl Default for PipelineCache {
    fn default() -> Self {
        PipelineCache {
            modules: Default::default(),
            pipelines: Default::default(),
            created: Default::default(),
            dump: Mutex::new(std::env::var_os("BEVRT_DUMP_SHADERS").map(PathBuf::from)),
            driver: None,
            unsaved: AtomicUsize::new(0),
        }
    }
}

/// The driver pipeline cache for `device`, initialised from its file (None where the device
/// lacks `PIPELINE_CACHE`, the backend has no cache key, no cache folder can be named, or
/// `BEVRT_PIPELINE_CACHE=0`).
pub(crate) fn driver_cache(
    device: &wgpu::Device,
    info: &wgpu::AdapterInfo,
    features: wgpu::Features,
) -> Option<(wgpu::PipelineCache, PathBuf)> {
    if !features.contains(wgpu::Features::PIPELINE_CACHE)
        || std::env::var("BEVRT_PIPELINE_CACHE").is_ok_and(|v| v == "0")
    {
        return None;
    }
    let name = wgpu::util::pipeline_cache_key(info)?;
    let path = crate::gpu::autotune::cache_path()?.parent()?.join(name);
    let data = std::fs::read(&path).ok();
    // SAFETY: the file holds only what `PipelineCache::get_data` returned for this adapter key
    // (written by `save_pipeline_cache`, atomically); wgpu checks its header against the
    // device and, with `fallback`, makes an empty cache from data it does not accept.
    let cache = unsafe {
        device.create_pipeline_cache(&wgpu::PipelineCacheDescriptor {
            label: Some("bevrt"),
            data: data.as_deref(),
            fallback: true,
        })
    };
    Some((cache, path))
}

impl PipelineCache {
    pub(crate) fn with_driver(driver: Option<(wgpu::PipelineCache, PathBuf)>) -> PipelineCache {
        PipelineCache {
            driver,
            ..PipelineCache::default()
        }
    }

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
                cache: self.pipelines.driver.as_ref().map(|(c, _)| c),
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
        // Another thread may have stored this key meanwhile: the first one stays.
        let mut map = lock(&self.pipelines.pipelines);
        if let Some(first) = map.get(&key) {
            return Ok(first.clone());
        }
        self.pipelines.created.fetch_add(1, Ordering::Relaxed);
        log::debug!("pipeline {key}");
        self.pipelines.unsaved.fetch_add(1, Ordering::Relaxed);
        map.insert(key, p.clone());
        Ok(p)
    }

    /// True where pipelines go through a persisted driver pipeline cache.
    pub fn has_pipeline_cache(&self) -> bool {
        self.pipelines.driver.is_some()
    }

    /// Writes the driver pipeline cache to its file when pipelines were created since the last
    /// save (atomically: a temporary file, then a rename). A failed write only logs a warning.
    pub fn save_pipeline_cache(&self) {
        let Some((cache, path)) = &self.pipelines.driver else {
            return;
        };
        if self.pipelines.unsaved.swap(0, Ordering::Relaxed) == 0 {
            return;
        }
        let Some(data) = cache.get_data() else {
            return;
        };
        let write = || -> std::io::Result<()> {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            let tmp = path.with_extension(format!("{}.tmp", std::process::id()));
            std::fs::write(&tmp, &data)?;
            std::fs::rename(&tmp, path)
        };
        if let Err(e) = write() {
            log::warn!("pipeline cache {}: not written: {e}", path.display());
        }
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
        let mut map = lock(&self.pipelines.modules);
        let (m, _) = map.entry(shader.name).or_insert((module, *shader));
        Ok(m.clone())
    }
}
