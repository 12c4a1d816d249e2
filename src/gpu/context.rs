//! The GPU context: one instance, one adapter, one device and queue, the pipeline cache
//! and a buffer pool. Everything that talks to wgpu directly lives under `gpu/`.

use std::sync::{Arc, Mutex, OnceLock};

use crate::error::{Error, Result};
use crate::gpu::pipelines::PipelineCache;
use crate::gpu::pool::BufferPool;

/// A headless compute context.
pub struct Context {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// Features enabled on the device (the adapter's TIMESTAMP_QUERY*, SHADER_F16, SUBGROUP,
    /// PIPELINE_CACHE when present).
    pub features: wgpu::Features,
    /// The adapter's own limits, requested in full (defaults cap storage bindings lower).
    pub limits: wgpu::Limits,
    pub(crate) pipelines: PipelineCache,
    pub(crate) pool: BufferPool,
    /// Device loss and errors outside any error scope (out of memory in a buffer or pipeline
    /// created off the load's thread, an internal error), written by wgpu's callbacks.
    health: Arc<Health>,
}

/// What wgpu's device callbacks reported. wgpu's default for an uncaptured error is to panic;
/// the handler installed in `Context::new` records it here instead, and the next
/// [`Context::check`] turns it into an `Error`.
#[derive(Default)]
struct Health {
    /// Set once the device is lost (destroyed, driver reset): every later check fails.
    lost: Mutex<Option<String>>,
    /// The first uncaptured error since the last check (later ones are logged only).
    pending: Mutex<Option<String>>,
}

impl Health {
    fn set(slot: &Mutex<Option<String>>, msg: String) {
        let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
        if s.is_none() {
            *s = Some(msg);
        }
    }
}

/// Features we use when the adapter has them; none is required.
fn wanted_features() -> wgpu::Features {
    wgpu::Features::TIMESTAMP_QUERY
        | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS
        | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
        | wgpu::Features::SHADER_F16
        | wgpu::Features::SUBGROUP
        | wgpu::Features::PIPELINE_CACHE
}

const NO_ADAPTER_HELP: &str = "wgpu found no usable adapter. On Debian/Ubuntu install the \
software Vulkan driver (lavapipe) with `sudo apt-get install -y mesa-vulkan-drivers`, or a GPU \
driver; WGPU_BACKEND (vulkan, metal, dx12, gl) and WGPU_ADAPTER_NAME select among adapters";

impl Context {
    /// Creates a context on the default adapter. `WGPU_BACKEND` restricts the backends,
    /// `WGPU_ADAPTER_NAME` picks an adapter by (case-insensitive) substring of its name and
    /// `WGPU_POWER_PREF` (low, high) sets the power preference.
    pub fn new() -> Result<Context> {
        pollster::block_on(Self::new_async())
    }

    /// One context per process, shared (tests and examples use it to avoid re-creating devices).
    /// A lost device is replaced by a new one on the next call, so that the next
    /// `Session::load` after a device loss works; sessions on the lost one keep failing.
    pub fn shared() -> Result<Arc<Context>> {
        type Shared = Mutex<Option<std::result::Result<Arc<Context>, String>>>;
        static SHARED: OnceLock<Shared> = OnceLock::new();
        let mut slot = SHARED
            .get_or_init(|| Mutex::new(None))
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        let stale = matches!(&*slot, Some(Ok(c)) if c.lost().is_some());
        if slot.is_none() || stale {
            *slot = Some(Context::new().map(Arc::new).map_err(|e| e.to_string()));
        }
        slot.clone()
            .unwrap_or_else(|| Err("no context".into()))
            .map_err(Error::NoAdapter)
    }

    async fn new_async() -> Result<Context> {
        // Without WGPU_BACKEND: the primary backends first, GL only when they have no adapter.
        // Initialising GL next to Vulkan buys nothing (lavapipe's GL adapter lacks most
        // features) and its context lock can time out on a loaded machine.
        let (instance, adapter) = match wgpu::Backends::from_env() {
            Some(backends) => {
                let instance = Self::instance(backends);
                let adapter = Self::choose_adapter(&instance, backends).await?;
                (instance, adapter)
            }
            None => {
                let primary = Self::instance(wgpu::Backends::PRIMARY);
                match Self::choose_adapter(&primary, wgpu::Backends::PRIMARY).await {
                    Ok(a) => (primary, a),
                    Err(first) => {
                        let gl = Self::instance(wgpu::Backends::GL);
                        // Neither: the primary backends' error says what to install.
                        let a = Self::choose_adapter(&gl, wgpu::Backends::GL)
                            .await
                            .map_err(|_| first)?;
                        (gl, a)
                    }
                }
            }
        };
        // The device keeps what it needs; the instance may go.
        drop(instance);
        let info = adapter.get_info();
        let features = adapter.features() & wanted_features();
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("bevrt"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| Error::Gpu(format!("request_device on `{}`: {e}", info.name)))?;
        log::info!("GPU adapter: {}", describe(&info));
        let mut limits = limits;
        // A smaller binding limit than the adapter's, to see how a model runs where bindings
        // are smaller (ops divide their work, `ops::divide`); never a larger one.
        if let Some(n) = std::env::var("BEVRT_MAX_BINDING_BYTES")
            .ok()
            .and_then(|v| v.trim().parse::<u64>().ok())
        {
            limits.max_storage_buffer_binding_size = limits.max_storage_buffer_binding_size.min(n);
        }
        let health = Arc::new(Health::default());
        {
            let h = health.clone();
            device.set_device_lost_callback(move |reason, msg| {
                log::error!("GPU device lost ({reason:?}): {msg}");
                Health::set(
                    &h.lost,
                    format!("the GPU device was lost ({reason:?}): {msg}"),
                );
            });
            let h = health.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                log::error!("GPU error: {e}");
                let kind = match e {
                    wgpu::Error::OutOfMemory { .. } => "out of GPU memory",
                    wgpu::Error::Validation { .. } => "GPU validation error",
                    wgpu::Error::Internal { .. } => "internal GPU error",
                };
                Health::set(&h.pending, format!("{kind}: {e}"));
            }));
        }
        let pipelines = PipelineCache::with_driver(crate::gpu::pipelines::driver_cache(
            &device, &info, features,
        ));
        Ok(Context {
            device,
            queue,
            info,
            features,
            limits,
            pipelines,
            pool: BufferPool::default(),
            health,
        })
    }

    /// The device's loss, if it was lost (destroyed, driver reset or out of memory).
    pub fn lost(&self) -> Option<String> {
        self.health
            .lost
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Err when the device is lost, or when an error happened outside any error scope since
    /// the last check (that one is reported once, then cleared: the device still works).
    /// Loads and runs call it, so a lost device or an out-of-memory is an error, not a panic.
    pub fn check(&self) -> Result<()> {
        if let Some(l) = self.lost() {
            return Err(Error::Gpu(format!(
                "{l}; load the model again (a new Session::load makes a new device)"
            )));
        }
        let pending = self
            .health
            .pending
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take();
        match pending {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }

    fn instance(backends: wgpu::Backends) -> wgpu::Instance {
        wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends,
            ..wgpu::InstanceDescriptor::new_without_display_handle_from_env()
        })
    }

    async fn choose_adapter(
        instance: &wgpu::Instance,
        backends: wgpu::Backends,
    ) -> Result<wgpu::Adapter> {
        let adapters = instance.enumerate_adapters(backends).await;
        if let Ok(name) = std::env::var("WGPU_ADAPTER_NAME") {
            let want = name.to_lowercase();
            let names: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
            return adapters
                .into_iter()
                .find(|a| a.get_info().name.to_lowercase().contains(&want))
                .ok_or_else(|| {
                    Error::NoAdapter(format!(
                        "WGPU_ADAPTER_NAME={name} matches none of the adapters: [{}]",
                        names.join("; ")
                    ))
                });
        }
        let power_preference = wgpu::PowerPreference::from_env().unwrap_or_default();
        if let Ok(a) = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference,
                ..Default::default()
            })
            .await
        {
            // lavapipe shows up on both Vulkan and GL; the GL one lacks most features.
            if a.get_info().backend != wgpu::Backend::Gl {
                return Ok(a);
            }
        }
        let rank = |a: &wgpu::Adapter| {
            let i = a.get_info();
            let backend = (i.backend == wgpu::Backend::Gl) as u8;
            let kind = match i.device_type {
                wgpu::DeviceType::DiscreteGpu => 0,
                wgpu::DeviceType::IntegratedGpu => 1,
                wgpu::DeviceType::VirtualGpu => 2,
                wgpu::DeviceType::Cpu => 3,
                wgpu::DeviceType::Other => 4,
            };
            (backend, kind)
        };
        adapters
            .into_iter()
            .min_by_key(rank)
            .ok_or_else(|| Error::NoAdapter(NO_ADAPTER_HELP.into()))
    }

    /// One line: adapter name, device type, backend, driver.
    pub fn describe(&self) -> String {
        describe(&self.info)
    }

    /// True on CPU adapters (lavapipe, SwiftShader, WARP): kernels choose barrier-free variants there.
    pub fn is_cpu(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// True on a CPU adapter whose subgroups are exactly 8 lanes (lavapipe: one SIMD vector of
    /// 8 consecutive local invocations): the kernels that share loads between lanes by
    /// broadcast (conv2d_k3sg) assume that layout, which Vulkan does not promise on GPUs.
    /// `BEVRT_SUBGROUPS=0` turns them off (A/B measurements, or a driver that misbehaves).
    pub fn has_subgroups_of_8(&self) -> bool {
        static OFF: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        let off = *OFF.get_or_init(|| std::env::var("BEVRT_SUBGROUPS").is_ok_and(|v| v == "0"));
        !off && self.is_cpu()
            && self.features.contains(wgpu::Features::SUBGROUP)
            && self.info.subgroup_min_size == 8
            && self.info.subgroup_max_size == 8
    }

    pub fn has_timestamps(&self) -> bool {
        self.features.contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Blocks until all submitted work is done; reports a lost device as an error.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .map(|_| ())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))
    }

    /// Maps the first `bytes` of a MAP_READ buffer (after the work that writes it has been
    /// submitted), waits, hands the bytes to `read`, unmaps. `what` names the read in errors.
    pub fn read_mapped<T>(
        &self,
        buffer: &wgpu::Buffer,
        bytes: u64,
        what: &str,
        read: impl FnOnce(&[u8]) -> T,
    ) -> Result<T> {
        let slice = buffer.slice(0..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|_| Error::Gpu(format!("{what}: map callback never ran")))?
            .map_err(|e| Error::Gpu(format!("{what}: {e}")))?;
        let value = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("{what}: {e}")))?;
            read(&view)
        };
        buffer.unmap();
        Ok(value)
    }

    /// Number of compute pipelines created so far (tests check that steady state creates none).
    pub fn pipelines_created(&self) -> usize {
        self.pipelines.created()
    }

    /// Number of GPU buffers allocated so far (tests check that steady state allocates none).
    pub fn buffers_allocated(&self) -> usize {
        self.pool.allocated()
    }
}

fn describe(i: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?} backend, driver {} {})",
        i.name, i.device_type, i.backend, i.driver, i.driver_info
    )
}

impl std::fmt::Debug for Context {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Context")
            .field("adapter", &self.describe())
            .finish_non_exhaustive()
    }
}
