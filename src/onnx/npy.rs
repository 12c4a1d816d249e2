//! .npy files for the CLI and tests: float32 (and int64 outputs) in C order.

use std::io::BufWriter;

use npyz::WriterBuilder;
use std::path::Path;

use crate::error::{Error, Result};
use crate::graph::ir::{Data, HostTensor};

/// Reads a .npy file as a host tensor: float32 as f32, int64 / int32 as i64 (`allow_int`);
/// any other dtype, Fortran order or a malformed file is an error naming the file.
pub fn read(path: &Path, allow_int: bool) -> Result<HostTensor> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let npy = npyz::NpyFile::new(&bytes[..])
        .map_err(|e| Error::data(path, format!("not a valid .npy file: {e}")))?;
    if npy.order() == npyz::Order::Fortran {
        return Err(Error::data(
            path,
            "Fortran-order arrays are not supported (save with C order)",
        ));
    }
    let descr = npy
        .dtype()
        .descr()
        .trim_matches(|c| c == '\'' || c == '"')
        .to_string();
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let bad = |e: std::io::Error| Error::data(path, format!("malformed .npy data: {e}"));
    let data = match descr.as_str() {
        "<f4" => Data::F32(npy.into_vec::<f32>().map_err(bad)?),
        "<i8" if allow_int => Data::I64(npy.into_vec::<i64>().map_err(bad)?),
        "<i4" if allow_int => Data::I64(
            npy.into_vec::<i32>()
                .map_err(bad)?
                .into_iter()
                .map(|v| v as i64)
                .collect(),
        ),
        other => {
            return Err(Error::data(
                path,
                format!(
                    "dtype `{other}` is not supported; expected float32 (`<f4`){}",
                    if allow_int { " or int64/int32" } else { "" }
                ),
            ))
        }
    };
    if data.len() != shape.iter().product::<usize>() {
        return Err(Error::data(
            path,
            format!(
                "shape {shape:?} needs {} values, the file holds {}",
                shape.iter().product::<usize>(),
                data.len()
            ),
        ));
    }
    Ok(HostTensor { shape, data })
}

/// Writes a host tensor as .npy (float32 or int64).
pub fn write(path: &Path, t: &HostTensor) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let shape: Vec<u64> = t.shape.iter().map(|&d| d as u64).collect();
    let io = |e: std::io::Error| Error::io(path, e);
    let mut w = BufWriter::new(file);
    match &t.data {
        Data::F32(v) => write_array(&mut w, &shape, v),
        Data::I64(v) => write_array(&mut w, &shape, v),
    }
    .map_err(io)
}

/// One .npy array of `v` in `T`'s own dtype.
fn write_array<T: npyz::AutoSerialize + Copy>(
    w: &mut impl std::io::Write,
    shape: &[u64],
    v: &[T],
) -> std::io::Result<()> {
    let mut n = npyz::WriteOptions::<T>::new()
        .default_dtype()
        .shape(shape)
        .writer(w)
        .begin_nd()?;
    n.extend(v.iter().copied())?;
    n.finish()
}

/// A graph output name as a file name: characters outside [A-Za-z0-9._-] become `_`.
pub fn file_name(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect()
}
