//! Image encoders for depth and range images: 16-bit grayscale PNG, 32-bit float grayscale
//! TIFF, and 8-bit RGB PNG for colour previews. Each returns the file's bytes, which the run
//! writes with its other outputs ([`crate::io::output::Outputs`]).

use crate::io::sink::WriteError;

fn encode_error(e: impl std::error::Error + Send + Sync + 'static) -> WriteError {
    WriteError::Encode(Box::new(e))
}

fn png(img: image::DynamicImage) -> Result<Vec<u8>, WriteError> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(encode_error)?;
    Ok(bytes.into_inner())
}

/// `width × height` 16-bit values, row 0 at the top, as a grayscale PNG.
pub(crate) fn png16(width: u32, height: u32, values: Vec<u16>) -> Result<Vec<u8>, WriteError> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, values)
        .expect("one value per pixel");
    png(image::DynamicImage::ImageLuma16(img))
}

/// `width × height` 8-bit RGB triples, row 0 at the top, as a PNG.
pub(crate) fn rgb_png(width: u32, height: u32, rgb: Vec<u8>) -> Result<Vec<u8>, WriteError> {
    let img = image::RgbImage::from_raw(width, height, rgb).expect("three bytes per pixel");
    png(image::DynamicImage::ImageRgb8(img))
}

/// `width × height` f32 values, row 0 at the top, as a 32-bit float grayscale TIFF.
pub(crate) fn tiff_f32(width: u32, height: u32, values: &[f32]) -> Result<Vec<u8>, WriteError> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    let mut enc = tiff::encoder::TiffEncoder::new(&mut bytes).map_err(encode_error)?;
    enc.write_image::<tiff::encoder::colortype::Gray32Float>(width, height, values)
        .map_err(encode_error)?;
    Ok(bytes.into_inner())
}
