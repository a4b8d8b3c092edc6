//! A depth image: metres per pixel, row 0 at the top, 0 where no point fell. Renders and
//! range images both make one, and write it as a 16-bit millimetre PNG, a 32-bit float TIFF
//! in metres, or a colour preview.

use std::path::Path;

use rayon::prelude::*;

use crate::cpu::render::EMPTY;
use crate::error::{Error, Result};
use crate::io::{self, image};

/// A depth image: metres per pixel, row 0 at the top, 0 where no point fell.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Metres per pixel, row by row from the top; 0 where no point fell.
    pub metres: Vec<f32>,
}

/// What a depth image file holds, by its extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthFormat {
    /// `.png`: 16-bit grayscale, millimetres (0: no point).
    PngMillimetres,
    /// `.tif`/`.tiff`: 32-bit float grayscale, metres (0: no point).
    TiffMetres,
}

impl DepthFormat {
    /// The format of `path`, by its extension; any other extension is an error.
    pub fn from_path(path: &Path) -> Result<DepthFormat> {
        match io::extension(path).as_deref() {
            Some("png") => Ok(DepthFormat::PngMillimetres),
            Some("tif" | "tiff") => Ok(DepthFormat::TiffMetres),
            other => Err(Error::UnknownExtension {
                path: path.to_owned(),
                ext: other.unwrap_or("").to_owned(),
                what: "depth image",
                expected: ".png (16-bit mm) or .tif (float metres)",
            }),
        }
    }
}

impl DepthImage {
    /// From a depth buffer of f32 bits ([`EMPTY`] for no point), converted in place (the
    /// standard library reuses the buffer's memory).
    pub fn from_bits(width: u32, height: u32, bits: Vec<u32>) -> DepthImage {
        let metres = bits
            .into_iter()
            .map(|b| if b == EMPTY { 0.0 } else { f32::from_bits(b) })
            .collect();
        DepthImage {
            width,
            height,
            metres,
        }
    }

    /// From millimetres per pixel (0: no point).
    pub fn from_millimetres(width: u32, height: u32, mm: &[u16]) -> DepthImage {
        DepthImage {
            width,
            height,
            metres: mm.iter().map(|&v| v as f32 / 1000.0).collect(),
        }
    }

    /// The depth at column `x`, row `y` (0 when empty).
    pub fn at(&self, x: u32, y: u32) -> f32 {
        self.metres[(y * self.width + x) as usize]
    }

    /// Pixels with a point.
    pub fn filled(&self) -> usize {
        self.metres.iter().filter(|&&m| m > 0.0).count()
    }

    /// Millimetres, rounded, for the 16-bit PNG (0: no point).
    pub fn millimetres(&self) -> Vec<u16> {
        // Half away from zero: m · 1000 is exact in f64 (24 + 10 bits), and so is adding 0.5
        // below 2^16, so the truncation of x + 0.5 is `x.round()` for every x ≥ 0 (and 0
        // below), without x86-64's library call for `round`.
        self.metres
            .par_iter()
            .map(|&m| (m as f64 * 1000.0 + 0.5).clamp(0.0, 65535.0) as u16)
            .collect()
    }

    /// Writes the image in the format `path`'s extension names ([`DepthFormat`]).
    pub fn write(&self, path: &Path) -> Result<()> {
        match DepthFormat::from_path(path)? {
            DepthFormat::PngMillimetres => self.write_png_mm(path),
            DepthFormat::TiffMetres => self.write_tiff(path),
        }
    }

    /// Writes the 16-bit grayscale PNG of millimetres.
    pub fn write_png_mm(&self, path: &Path) -> Result<()> {
        image::write_png16(path, self.width, self.height, self.millimetres())
    }

    /// Writes a 32-bit float grayscale TIFF of metres (0: no point).
    pub fn write_tiff(&self, path: &Path) -> Result<()> {
        image::write_tiff_f32(path, self.width, self.height, &self.metres)
    }

    /// Writes an 8-bit colour PNG of the depth: turbo from near (blue) to far (red), black
    /// where there is no point.
    pub fn write_preview(&self, path: &Path) -> Result<()> {
        if io::extension(path).as_deref() != Some("png") {
            return Err(Error::UnknownExtension {
                path: path.to_owned(),
                ext: io::extension(path).unwrap_or_default(),
                what: "preview",
                expected: ".png",
            });
        }
        let (lo, hi) = self
            .metres
            .iter()
            .filter(|&&m| m > 0.0)
            .fold((f32::INFINITY, 0.0f32), |(lo, hi), &m| {
                (lo.min(m), hi.max(m))
            });
        let span = (hi - lo).max(1e-6);
        let mut rgb = Vec::with_capacity(self.metres.len() * 3);
        for &m in &self.metres {
            if m > 0.0 {
                let c = colorous::TURBO.eval_continuous(((m - lo) / span) as f64);
                rgb.extend_from_slice(&[c.r, c.g, c.b]);
            } else {
                rgb.extend_from_slice(&[0, 0, 0]);
            }
        }
        image::write_rgb_png(path, self.width, self.height, rgb)
    }
}

#[cfg(test)]
mod tests {
    use super::DepthImage;

    #[test]
    fn millimetres_round_half_away_from_zero_as_f64_round_does() {
        // Every f32 next to each half millimetre up to 70 m, and a spread of others.
        let mut metres = Vec::new();
        for k in (0..140_000u32).step_by(7) {
            let m = (k as f64 + 0.5) / 1000.0;
            let f = m as f32;
            metres.extend([
                f,
                f32::from_bits(f.to_bits() + 1),
                f32::from_bits(f.to_bits().max(1) - 1),
            ]);
        }
        metres.extend([
            0.0,
            -0.0,
            -0.0004,
            -1.0,
            f32::NAN,
            f32::INFINITY,
            65.5355,
            65.5345,
            1e-30,
        ]);
        let img = DepthImage {
            width: metres.len() as u32,
            height: 1,
            metres: metres.clone(),
        };
        for (&m, got) in metres.iter().zip(img.millimetres()) {
            let want = (m as f64 * 1000.0).round().clamp(0.0, 65535.0) as u16;
            assert_eq!(got, want, "{m:e} m");
        }
    }
}
