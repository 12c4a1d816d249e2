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
        // float16 and float64 compute in float32 (the graph's float type).
        "<f2" => Data::F32(
            npy.into_vec::<u16>()
                .map_err(bad)?
                .into_iter()
                .map(f16_to_f32)
                .collect(),
        ),
        "<f8" => Data::F32(
            npy.into_vec::<f64>()
                .map_err(bad)?
                .into_iter()
                .map(|v| v as f32)
                .collect(),
        ),
        "<i8" if allow_int => Data::I64(npy.into_vec::<i64>().map_err(bad)?),
        "|b1" | "|u1" if allow_int => Data::I64(
            npy.into_vec::<u8>()
                .map_err(bad)?
                .into_iter()
                .map(i64::from)
                .collect(),
        ),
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
                "dtype `{other}` is not supported; expected float32 (`<f4`), float16 or float64{}",
                if allow_int {
                    ", int64, int32, uint8 or bool"
                } else {
                    ""
                }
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

/// IEEE half to single precision (exact: every f16 is an f32).
fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match (exp, frac) {
        (0, 0) => sign,
        // Subnormal: frac * 2^-24.
        (0, f) => {
            let v = f as f32 * f32::powi(2.0, -24);
            return if sign != 0 { -v } else { v };
        }
        (0x1f, 0) => sign | 0x7f80_0000,
        (0x1f, f) => sign | 0x7fc0_0000 | (f << 13),
        (e, f) => sign | ((e + 127 - 15) << 23) | (f << 13),
    };
    f32::from_bits(bits)
}

/// Writes a host tensor as .npy (float32 or int64).
pub fn write(path: &Path, t: &HostTensor) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let shape: Vec<u64> = t.shape.iter().map(|&d| d as u64).collect();
    let io = |e: std::io::Error| Error::io(path, e);
    let mut w = BufWriter::new(file);
    match &t.data {
        Data::F32(v) => {
            let mut n = npyz::WriteOptions::<f32>::new()
                .default_dtype()
                .shape(&shape)
                .writer(&mut w)
                .begin_nd()
                .map_err(io)?;
            n.extend(v.iter().copied()).map_err(io)?;
            n.finish().map_err(io)?;
        }
        Data::I64(v) => {
            let mut n = npyz::WriteOptions::<i64>::new()
                .default_dtype()
                .shape(&shape)
                .writer(&mut w)
                .begin_nd()
                .map_err(io)?;
            n.extend(v.iter().copied()).map_err(io)?;
            n.finish().map_err(io)?;
        }
    }
    Ok(())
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
