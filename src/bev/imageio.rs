//! Image reading (PNG, JPEG) and atomic PNG writing for class images (RGB8).

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// An RGB8 image, row-major interleaved.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl RgbImage {
    pub fn new(width: usize, height: usize) -> RgbImage {
        RgbImage {
            width,
            height,
            data: vec![0; width * height * 3],
        }
    }
}

/// The largest image side read (pixels). A PNG header states its size before any pixel, so a
/// 40-byte file could otherwise ask for gigabytes; 16384 is above any camera or BEV grid.
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// The most bytes one image decode may allocate (an RGBA 16384 x 8192 frame).
pub const MAX_IMAGE_ALLOC: u64 = 512 << 20;

/// Reads an image file as RGB8 (an alpha channel is dropped, grey is expanded).
/// A corrupt or truncated file is an error naming its path.
pub fn read_rgb8(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_rgb8(&bytes, path)
}

/// [`read_rgb8`] on a file's bytes (`path` names it in errors): the format is guessed from the
/// content, and an image larger than [`MAX_IMAGE_SIDE`] on a side is refused before decoding.
pub fn decode_rgb8(bytes: &[u8], path: &Path) -> Result<RgbImage> {
    check_png_palette(bytes, path)?;
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_ALLOC);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| Error::data(path, format!("cannot decode image: {e}")))?;
    let rgb = img.into_rgb8();
    let (w, h) = rgb.dimensions();
    Ok(RgbImage {
        width: w as usize,
        height: h as usize,
        data: rgb.into_raw(),
    })
}

/// Refuses a PNG whose palette (PLTE) is not whole RGB entries (a multiple of 3 bytes, at most
/// 256 entries): png 0.18.1 panics on such a palette when it expands an indexed image (a fuzz
/// finding, camera_png). Only the chunk headers are read; anything else is the decoder's.
fn check_png_palette(bytes: &[u8], path: &Path) -> Result<()> {
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Ok(());
    }
    let mut at = 8usize;
    while let Some(head) = bytes.get(at..at + 8) {
        let len = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        match &head[4..8] {
            b"PLTE" if len % 3 != 0 || len == 0 || len > 768 => {
                return Err(Error::data(
                    path,
                    format!("cannot decode image: PNG palette of {len} bytes (whole RGB entries, 1 to 256, expected)"),
                ))
            }
            b"IEND" => break,
            _ => {}
        }
        // length, type, data, CRC
        at = match at.checked_add(12).and_then(|a| a.checked_add(len)) {
            Some(a) => a,
            None => break,
        };
    }
    Ok(())
}

/// Writes an RGB8 PNG via a temporary file in the same folder and a rename, so an
/// interrupted run never leaves a half-written PNG under the final name.
pub fn write_png_rgb8(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    if rgb.len() != width * height * 3 {
        return Err(Error::data(
            path,
            format!("{} bytes for a {width}x{height} RGB image", rgb.len()),
        ));
    }
    let tmp = temp_name(path);
    let res = image::save_buffer_with_format(
        &tmp,
        rgb,
        width as u32,
        height as u32,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    );
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::data(path, format!("cannot write PNG: {e}")));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

fn temp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp{}", std::process::id()))
}
