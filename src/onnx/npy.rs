//! .npy files for the CLI and tests: float32 (and int64 outputs) in C order.

use std::io::BufWriter;

use npyz::WriterBuilder;
use std::path::Path;

use crate::error::{Error, Result};
use crate::graph::ir::{Data, HostTensor};

/// Reads a .npy file as a host tensor: float32 / float16 / float64 as f32, (u)int8..64 and
/// bool as i64 (`allow_int`);
/// any other dtype, Fortran order or a malformed file is an error naming the file.
pub fn read(path: &Path, allow_int: bool) -> Result<HostTensor> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    read_bytes(&bytes, path, allow_int)
}

/// [`read`] on a file's bytes; `path` names it in errors.
pub fn read_bytes(bytes: &[u8], path: &Path, allow_int: bool) -> Result<HostTensor> {
    check_nesting(bytes, path)?;
    let npy = npyz::NpyFile::new(bytes)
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
    let shape: Vec<usize> = npy
        .shape()
        .iter()
        .map(|&d| usize::try_from(d).unwrap_or(usize::MAX))
        .collect();
    let n = crate::tensor::limited_numel(&shape, &path.display().to_string())?;
    let raw = data_offset(bytes)
        .and_then(|o| bytes.get(o..))
        .ok_or_else(|| Error::data(path, "malformed .npy header"))?;
    // Little-endian words of `w` bytes, decoded by `f` (the header fixed the element type).
    let words = |w: usize| -> Result<std::slice::ChunksExact<'_, u8>> {
        // n <= MAX_ELEMENTS and w <= 8: no overflow.
        if raw.len() < n * w {
            return Err(Error::data(
                path,
                format!(
                    "shape {shape:?} needs {} bytes of data, the file holds {}",
                    n * w,
                    raw.len()
                ),
            ));
        }
        Ok(raw[..n * w].chunks_exact(w))
    };
    let le = |c: &[u8]| c.iter().rev().fold(0u64, |acc, &b| (acc << 8) | b as u64);
    let int = |signed_bits: Option<u32>, w: usize| -> Result<Data> {
        Ok(Data::I64(
            words(w)?
                .map(|c| {
                    let v = le(c);
                    match signed_bits {
                        // Sign-extend a two's-complement word.
                        Some(bits) => ((v << (64 - bits)) as i64) >> (64 - bits),
                        None => v as i64,
                    }
                })
                .collect(),
        ))
    };
    let data = match descr.as_str() {
        "<f4" => Data::F32(words(4)?.map(|c| f32::from_bits(le(c) as u32)).collect()),
        // float16 and float64 compute in float32 (the graph's float type).
        "<f2" => Data::F32(words(2)?.map(|c| f16_to_f32(le(c) as u16)).collect()),
        "<f8" => Data::F32(words(8)?.map(|c| f64::from_bits(le(c)) as f32).collect()),
        "<i8" if allow_int => int(Some(64), 8)?,
        "<i4" if allow_int => int(Some(32), 4)?,
        "<i2" if allow_int => int(Some(16), 2)?,
        "|i1" if allow_int => int(Some(8), 1)?,
        "<u8" if allow_int => int(None, 8)?,
        "<u4" if allow_int => int(None, 4)?,
        "<u2" if allow_int => int(None, 2)?,
        "|u1" | "|b1" if allow_int => int(None, 1)?,
        other => {
            return Err(Error::data(
                path,
                format!(
                "dtype `{other}` is not supported; expected float32 (`<f4`), float16 or float64{}",
                if allow_int {
                    ", (u)int8 to (u)int64 or bool"
                } else {
                    ""
                }
            ),
            ))
        }
    };
    if data.len() != n {
        return Err(Error::data(
            path,
            format!(
                "shape {shape:?} needs {n} values, the file holds {}",
                data.len()
            ),
        ));
    }
    Ok(HostTensor { shape, data })
}

/// The deepest bracket nesting of a header npyz is given: a C-order header is a dict holding a
/// shape tuple (depth 2; structured dtypes, refused anyway, add a list and tuples). npyz's
/// Python-literal parser backtracks exponentially in nesting: a 155-byte header of unbalanced
/// `{` took seconds (a fuzz finding), so deeper headers are refused before it parses.
const MAX_HEADER_NESTING: usize = 4;

fn check_nesting(bytes: &[u8], path: &Path) -> Result<()> {
    let Some(end) = data_offset(bytes) else {
        return Ok(()); // npyz names what is wrong with the magic or the length
    };
    let header = bytes.get(10..end.min(bytes.len())).unwrap_or(&[]);
    let mut depth = 0usize;
    for &b in header {
        match b {
            b'{' | b'[' | b'(' => depth += 1,
            b'}' | b']' | b')' => depth = depth.saturating_sub(1),
            _ => {}
        }
        if depth > MAX_HEADER_NESTING {
            return Err(Error::data(
                path,
                format!("malformed .npy header: brackets nested deeper than {MAX_HEADER_NESTING}"),
            ));
        }
    }
    // The shape's element count, before npyz multiplies the dims itself (which overflows, and
    // panics in a debug build, on dims like 2^40 x 2^40).
    let text = String::from_utf8_lossy(header);
    let dims = text.find("'shape'").and_then(|at| {
        let rest = &text[at..];
        let open = rest.find('(')?;
        let close = rest[open..].find(')')? + open;
        rest[open + 1..close]
            .split(',')
            .map(str::trim)
            .filter(|d| !d.is_empty())
            .map(|d| d.parse::<u64>().ok())
            .collect::<Option<Vec<u64>>>()
    });
    if let Some(dims) = dims {
        let n = dims.iter().try_fold(1u64, |n, &d| n.checked_mul(d));
        if n.is_none_or(|n| n > crate::tensor::MAX_ELEMENTS as u64) {
            return Err(Error::data(
                path,
                format!(
                    "shape {dims:?} has more than {} elements",
                    crate::tensor::MAX_ELEMENTS
                ),
            ));
        }
    }
    Ok(())
}

/// Where the array data starts: after the magic, version, header length and header.
fn data_offset(bytes: &[u8]) -> Option<usize> {
    if bytes.get(..6)? != b"\x93NUMPY" {
        return None;
    }
    match bytes.get(6)? {
        1 => Some(10 + u16::from_le_bytes([*bytes.get(8)?, *bytes.get(9)?]) as usize),
        _ => Some(12 + u32::from_le_bytes(bytes.get(8..12)?.try_into().ok()?) as usize),
    }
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
