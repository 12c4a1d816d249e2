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

/// Reads an image file as RGB8 (an alpha channel is dropped, grey is expanded).
/// A corrupt or truncated file is an error naming its path.
pub fn read_rgb8(path: &Path) -> Result<RgbImage> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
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
