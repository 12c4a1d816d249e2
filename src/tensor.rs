//! Tensors: `Tensor` is a plain CPU f32 array with a shape (row-major, NCHW for 4-D), used by
//! CPU twins, tests and I/O; `GpuTensor` is the same data in a GPU storage buffer.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::pool::PooledBuffer;
use crate::gpu::Context;

/// Element type, one vocabulary for the graph and the GPU. f32 is the compute type; i64 carries
/// shapes, indices and axes (host-side: folded on the CPU, never a GPU buffer); u32 holds GPU
/// indices (argmax) and i32 integer GPU tensors. Every GPU element is 4 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    F32,
    I64,
    U32,
    I32,
}

impl DType {
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "float32",
            DType::I64 => "int64",
            DType::U32 => "uint32",
            DType::I32 => "int32",
        }
    }
}

pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// The most elements one tensor may hold (2^28: 1 GiB as f32, more than any GPU binds in one
/// storage buffer under wgpu's limits). Shapes come from model files, so a size field must not
/// be able to ask for an allocation the host cannot make: import, shape inference and `.npy`
/// reading refuse larger tensors with an error naming the tensor.
pub const MAX_ELEMENTS: usize = 1 << 28;

/// The element count of `shape` if it is at most [`MAX_ELEMENTS`] (None: larger, or the
/// product overflows).
pub fn checked_numel(shape: &[usize]) -> Option<usize> {
    shape
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .filter(|&n| n <= MAX_ELEMENTS)
}

/// [`checked_numel`] as an error naming `what` (a tensor, value or file).
pub fn limited_numel(shape: &[usize], what: &str) -> Result<usize> {
    checked_numel(shape).ok_or_else(|| {
        Error::invalid(
            what,
            format!(
                "shape {shape:?} has more than {MAX_ELEMENTS} elements (the runtime's limit for one tensor)"
            ),
        )
    })
}

pub fn shape_str(shape: &[usize]) -> String {
    format!("{shape:?}")
}

/// A CPU tensor of f32.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Tensor {
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Tensor> {
        if numel(&shape) != data.len() {
            return Err(Error::invalid(
                "tensor",
                format!(
                    "shape {shape:?} needs {} values, got {}",
                    numel(&shape),
                    data.len()
                ),
            ));
        }
        Ok(Tensor { shape, data })
    }
    pub fn zeros(shape: &[usize]) -> Tensor {
        Tensor {
            shape: shape.to_vec(),
            data: vec![0.0; numel(shape)],
        }
    }
    pub fn numel(&self) -> usize {
        self.data.len()
    }
    /// The shape as (N, C, H, W), or an error naming `op` and `name` when it is not 4-D.
    pub fn dims4(&self, op: &str, name: &str) -> Result<[usize; 4]> {
        dims4(&self.shape, op, name)
    }
    /// Index of (n, c, h, w) in a 4-D tensor.
    #[inline]
    pub fn at4(&self, n: usize, c: usize, h: usize, w: usize) -> f32 {
        let [_, cc, hh, ww] = [self.shape[0], self.shape[1], self.shape[2], self.shape[3]];
        self.data[((n * cc + c) * hh + h) * ww + w]
    }
}

/// A 4-D shape or an error naming the op and tensor.
pub fn dims4(shape: &[usize], op: &str, name: &str) -> Result<[usize; 4]> {
    match shape {
        [n, c, h, w] => Ok([*n, *c, *h, *w]),
        _ => Err(Error::shape(
            op,
            name,
            "a 4-D (N, C, H, W) tensor",
            shape_str(shape),
        )),
    }
}

/// A tensor in a GPU storage buffer (4 bytes per element), from `offset` bytes on: most own
/// their buffer from 0; [`GpuTensor::part`] views a contiguous piece of another (ops split work
/// over the storage-binding limit with them, `ops::split`).
#[derive(Clone)]
pub struct GpuTensor {
    pub shape: Vec<usize>,
    pub dtype: DType,
    buf: Arc<PooledBuffer>,
    offset: u64,
}

impl GpuTensor {
    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }
    /// Bytes of data (not of the possibly larger buffer).
    pub fn bytes(&self) -> u64 {
        (self.numel().max(1) * 4) as u64
    }
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buf.buffer()
    }
    /// Where the tensor's data starts in [`GpuTensor::buffer`], in bytes.
    pub fn offset(&self) -> u64 {
        self.offset
    }
    pub fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: self.buf.buffer(),
            offset: self.offset,
            size: wgpu::BufferSize::new(self.bytes()),
        })
    }
    /// The contiguous piece of shape `shape` that starts `start` elements into this tensor.
    pub fn part(&self, start: usize, shape: Vec<usize>) -> Result<GpuTensor> {
        if start + numel(&shape) > self.numel() {
            return Err(Error::shape(
                "part",
                "view",
                format!("at most {} elements from {start}", self.numel()),
                shape_str(&shape),
            ));
        }
        Ok(GpuTensor {
            shape,
            dtype: self.dtype,
            buf: self.buf.clone(),
            offset: self.offset + 4 * start as u64,
        })
    }
    /// A view of the same buffer with another shape of the same element count (reshape is free).
    pub fn reshaped(&self, shape: Vec<usize>) -> Result<GpuTensor> {
        if numel(&shape) != self.numel() {
            return Err(Error::shape(
                "reshape",
                "input",
                format!("{} elements", self.numel()),
                shape_str(&shape),
            ));
        }
        self.part(0, shape)
    }
    /// True when both share one buffer.
    pub fn same_buffer(&self, other: &GpuTensor) -> bool {
        Arc::ptr_eq(&self.buf, &other.buf)
    }
}

const TENSOR_USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);
const READBACK_USAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::MAP_READ.union(wgpu::BufferUsages::COPY_DST);

impl Context {
    /// An uninitialised (pool-recycled) GPU tensor; ops overwrite every element.
    pub fn empty(&self, shape: &[usize], dtype: DType) -> Result<GpuTensor> {
        let bytes = (numel(shape).max(1) * 4) as u64;
        if bytes > self.limits.max_buffer_size {
            return Err(Error::Gpu(format!(
                "tensor of shape {shape:?} needs {bytes} bytes, over the adapter's buffer limit of {}",
                self.limits.max_buffer_size
            )));
        }
        let buf = self.pool.get(&self.device, bytes, TENSOR_USAGE);
        Ok(GpuTensor {
            shape: shape.to_vec(),
            dtype,
            buf: Arc::new(buf),
            offset: 0,
        })
    }

    pub fn upload(&self, t: &Tensor) -> Result<GpuTensor> {
        let g = self.empty(&t.shape, DType::F32)?;
        self.write(&g, &t.data)?;
        Ok(g)
    }

    pub fn upload_u32(&self, shape: &[usize], data: &[u32]) -> Result<GpuTensor> {
        if numel(shape) != data.len() {
            return Err(Error::invalid(
                "upload",
                format!(
                    "shape {shape:?} needs {} values, got {}",
                    numel(shape),
                    data.len()
                ),
            ));
        }
        let g = self.empty(shape, DType::U32)?;
        self.queue
            .write_buffer(g.buffer(), g.offset, bytemuck::cast_slice(data));
        Ok(g)
    }

    /// Overwrites a GPU tensor's contents (same element count).
    pub fn write(&self, g: &GpuTensor, data: &[f32]) -> Result<()> {
        if data.len() != g.numel() {
            return Err(Error::shape(
                "write",
                "data",
                format!("{} values for {:?}", g.numel(), g.shape),
                data.len().to_string(),
            ));
        }
        if !data.is_empty() {
            self.queue
                .write_buffer(g.buffer(), g.offset, bytemuck::cast_slice(data));
        }
        Ok(())
    }

    /// Reads a tensor back (waits for the GPU).
    pub fn download(&self, g: &GpuTensor) -> Result<Tensor> {
        let mut data = vec![0f32; g.numel()];
        self.read_words(g, bytemuck::cast_slice_mut(&mut data))?;
        Ok(Tensor {
            shape: g.shape.clone(),
            data,
        })
    }

    pub fn download_u32(&self, g: &GpuTensor) -> Result<Vec<u32>> {
        let mut data = vec![0u32; g.numel()];
        self.read_words(g, &mut data)?;
        Ok(data)
    }

    /// Copies a tensor's 4-byte words into `out` (len = numel) through a pooled staging buffer.
    pub fn read_words(&self, g: &GpuTensor, out: &mut [u32]) -> Result<()> {
        if out.len() != g.numel() {
            return Err(Error::invalid(
                "download",
                format!("output holds {} words, tensor has {}", out.len(), g.numel()),
            ));
        }
        if out.is_empty() {
            return Ok(());
        }
        let bytes = g.bytes();
        let staging = self.pool.get(&self.device, bytes, READBACK_USAGE);
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("readback"),
            });
        enc.copy_buffer_to_buffer(g.buffer(), g.offset, staging.buffer(), 0, bytes);
        self.queue.submit([enc.finish()]);
        self.read_mapped(staging.buffer(), bytes, "read-back", |view| {
            out.copy_from_slice(bytemuck::cast_slice(view))
        })
    }
}

/// Host data of a constant or an I/O tensor.
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

/// `Data` of the variant `$d` has, `$e` made from its values `$v` (a Vec of either type).
#[macro_export]
macro_rules! map_data {
    ($d:expr, |$v:ident| $e:expr) => {
        match $d {
            $crate::tensor::Data::F32($v) => $crate::tensor::Data::F32($e),
            $crate::tensor::Data::I64($v) => $crate::tensor::Data::I64($e),
        }
    };
}

impl Data {
    /// The elements at `offsets`, in that order (a gather on the host).
    pub fn pick(&self, offsets: &[usize]) -> Data {
        map_data!(self, |v| offsets.iter().map(|&o| v[o]).collect())
    }
    pub fn len(&self) -> usize {
        match self {
            Data::F32(v) => v.len(),
            Data::I64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn dtype(&self) -> DType {
        match self {
            Data::F32(_) => DType::F32,
            Data::I64(_) => DType::I64,
        }
    }
}

/// A host tensor of either dtype: constants, graph inputs and outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Data,
}

impl HostTensor {
    pub fn f32(shape: Vec<usize>, v: Vec<f32>) -> HostTensor {
        HostTensor {
            shape,
            data: Data::F32(v),
        }
    }
    pub fn i64(shape: Vec<usize>, v: Vec<i64>) -> HostTensor {
        HostTensor {
            shape,
            data: Data::I64(v),
        }
    }
    pub fn dtype(&self) -> DType {
        self.data.dtype()
    }
    pub fn numel(&self) -> usize {
        self.data.len()
    }
    /// Values as i64 (f32 truncated), for attribute-like inputs.
    pub fn as_i64(&self) -> Vec<i64> {
        match &self.data {
            Data::I64(v) => v.clone(),
            Data::F32(v) => v.iter().map(|&x| x as i64).collect(),
        }
    }
    /// Values as f32 (i64 converted), e.g. for indices read back as floats.
    pub fn as_f32(&self) -> Vec<f32> {
        match &self.data {
            Data::F32(v) => v.clone(),
            Data::I64(v) => v.iter().map(|&x| x as f32).collect(),
        }
    }
    pub fn to_tensor(&self) -> Tensor {
        Tensor {
            shape: self.shape.clone(),
            data: self.as_f32(),
        }
    }
}

impl From<Tensor> for HostTensor {
    fn from(t: Tensor) -> HostTensor {
        HostTensor {
            shape: t.shape,
            data: Data::F32(t.data),
        }
    }
}
