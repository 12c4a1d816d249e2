//! A pool of GPU buffers keyed by size, so repeated runs of the same shapes allocate nothing:
//! a dropped tensor's buffer goes back to the pool and the next request of that size reuses it.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// Storage buffers are bound at offsets aligned to 256 bytes, and sizes are rounded to that too
/// so that near-equal requests share buffers.
pub const BUFFER_ALIGN: u64 = 256;

pub fn round_size(bytes: u64) -> u64 {
    bytes.max(16).div_ceil(BUFFER_ALIGN) * BUFFER_ALIGN
}

#[derive(Default)]
pub(crate) struct PoolInner {
    free: Mutex<HashMap<(u64, u32), Vec<wgpu::Buffer>>>,
    allocated: AtomicUsize,
}

#[derive(Default, Clone)]
pub(crate) struct BufferPool {
    inner: Arc<PoolInner>,
}

/// A buffer on loan from the pool; returned to it on drop.
pub struct PooledBuffer {
    buffer: Option<wgpu::Buffer>,
    key: (u64, u32),
    pool: Arc<PoolInner>,
}

impl PooledBuffer {
    pub fn buffer(&self) -> &wgpu::Buffer {
        // Only `drop` takes the buffer out.
        self.buffer
            .as_ref()
            .expect("pooled buffer present until drop")
    }
    pub fn size(&self) -> u64 {
        self.key.0
    }
}

impl Drop for PooledBuffer {
    fn drop(&mut self) {
        if let Some(b) = self.buffer.take() {
            let mut free = self.pool.free.lock().unwrap_or_else(|p| p.into_inner());
            free.entry(self.key).or_default().push(b);
        }
    }
}

impl BufferPool {
    pub(crate) fn allocated(&self) -> usize {
        self.inner.allocated.load(Ordering::Relaxed)
    }

    pub(crate) fn get(
        &self,
        device: &wgpu::Device,
        bytes: u64,
        usage: wgpu::BufferUsages,
    ) -> PooledBuffer {
        let key = (round_size(bytes), usage.bits());
        let reused = {
            let mut free = self.inner.free.lock().unwrap_or_else(|p| p.into_inner());
            free.get_mut(&key).and_then(|v| v.pop())
        };
        let buffer = reused.unwrap_or_else(|| {
            self.inner.allocated.fetch_add(1, Ordering::Relaxed);
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("bevrt pooled"),
                size: key.0,
                usage,
                mapped_at_creation: false,
            })
        });
        PooledBuffer {
            buffer: Some(buffer),
            key,
            pool: self.inner.clone(),
        }
    }
}
