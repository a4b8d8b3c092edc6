//! Image encoders for depth and range images: 16-bit grayscale PNG, 32-bit float grayscale
//! TIFF, and 8-bit RGB PNG for colour previews. Each writes its file atomically.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_whole;

fn encode_error(path: &Path, e: impl std::error::Error + Send + Sync + 'static) -> Error {
    Error::Encode {
        path: path.to_owned(),
        source: Box::new(e),
    }
}

fn write_png(path: &Path, img: image::DynamicImage) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| encode_error(path, e))?;
    write_whole(path, bytes.get_ref())
}

/// Writes `width × height` 16-bit values, row 0 at the top, as a grayscale PNG.
pub fn write_png16(path: &Path, width: u32, height: u32, values: Vec<u16>) -> Result<()> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, values)
        .expect("one value per pixel");
    write_png(path, image::DynamicImage::ImageLuma16(img))
}

/// Writes `width × height` 8-bit RGB triples, row 0 at the top, as a PNG.
pub fn write_rgb_png(path: &Path, width: u32, height: u32, rgb: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(width, height, rgb).expect("three bytes per pixel");
    write_png(path, image::DynamicImage::ImageRgb8(img))
}

/// Writes `width × height` f32 values, row 0 at the top, as a 32-bit float grayscale TIFF.
pub fn write_tiff_f32(path: &Path, width: u32, height: u32, values: &[f32]) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    let mut enc = tiff::encoder::TiffEncoder::new(&mut bytes).map_err(|e| encode_error(path, e))?;
    enc.write_image::<tiff::encoder::colortype::Gray32Float>(width, height, values)
        .map_err(|e| encode_error(path, e))?;
    write_whole(path, bytes.get_ref())
}
