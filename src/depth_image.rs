//! A depth image: metres per pixel, row 0 at the top, 0 where no point fell. Renders and
//! range images both make one, and write it as a 16-bit millimetre PNG, a 32-bit float TIFF
//! in metres, or a colour preview.

use std::path::Path;

use rayon::prelude::*;

use crate::cpu::render::EMPTY;
use crate::error::{Error, Result};
use crate::io::image;
use crate::io::output::{Files, Outputs};
use crate::io::sink::WriteError;
use crate::io::source::extension;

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
        match extension(path).as_deref() {
            Some("png") => Ok(DepthFormat::PngMillimetres),
            Some("tif" | "tiff") => Ok(DepthFormat::TiffMetres),
            other => Err(Error::write(
                path,
                WriteError::UnknownExtension {
                    ext: other.unwrap_or("").to_owned(),
                    what: "depth image",
                    expected: ".png (16-bit mm) or .tif (float metres)",
                },
            )),
        }
    }

    /// The format's name for messages.
    pub fn name(self) -> &'static str {
        match self {
            DepthFormat::PngMillimetres => "PNG",
            DepthFormat::TiffMetres => "TIFF",
        }
    }

    /// The format of a colour preview's path: `.png` only.
    pub fn check_preview(path: &Path) -> Result<()> {
        if extension(path).as_deref() != Some("png") {
            return Err(Error::write(
                path,
                WriteError::UnknownExtension {
                    ext: extension(path).unwrap_or_default(),
                    what: "preview",
                    expected: ".png",
                },
            ));
        }
        Ok(())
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

    /// Pixels farther than a 16-bit millimetre PNG holds (65.535 m): written as 65535.
    pub fn saturated(&self) -> usize {
        self.metres.iter().filter(|&&m| m as f64 > 65.5355).count()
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

    /// The file of the image in `format`.
    pub fn encode(&self, format: DepthFormat) -> std::result::Result<Vec<u8>, WriteError> {
        match format {
            DepthFormat::PngMillimetres => {
                image::png16(self.width, self.height, self.millimetres())
            }
            DepthFormat::TiffMetres => image::tiff_f32(self.width, self.height, &self.metres),
        }
    }

    /// An 8-bit colour PNG of the depth: turbo from near (blue) to far (red), black where
    /// there is no point.
    pub fn encode_preview(&self) -> std::result::Result<Vec<u8>, WriteError> {
        image::rgb_png(self.width, self.height, self.preview_rgb())
    }

    /// The preview's pixels, RGB row by row: turbo from near (blue) to far (red), black where
    /// there is no point.
    pub fn preview_rgb(&self) -> Vec<u8> {
        let (lo, hi) = self
            .metres
            .iter()
            .filter(|&&m| m > 0.0)
            .fold((f32::INFINITY, 0.0f32), |(lo, hi), &m| {
                (lo.min(m), hi.max(m))
            });
        let span = (hi - lo).max(1e-6);
        self.metres
            .par_iter()
            .flat_map_iter(|&m| {
                if m > 0.0 {
                    let c = colorous::TURBO.eval_continuous(((m - lo) / span) as f64);
                    [c.r, c.g, c.b]
                } else {
                    [0, 0, 0]
                }
            })
            .collect()
    }

    /// Writes the image in the format `path`'s extension names ([`DepthFormat`]), and a
    /// colour preview when `preview` names one, together (both or neither appear).
    pub fn write(&self, path: &Path, preview: Option<&Path>) -> Result<()> {
        let format = DepthFormat::from_path(path)?;
        if let Some(p) = preview {
            DepthFormat::check_preview(p)?;
        }
        let mut outputs = Outputs::new(&Files::new());
        outputs.claim(path, format.name())?;
        if let Some(p) = preview {
            outputs.claim(p, "PNG")?;
        }
        let encoded = self.encode(format).map_err(|e| Error::write(path, e))?;
        outputs.put(path, encoded)?;
        if let Some(p) = preview {
            let encoded = self.encode_preview().map_err(|e| Error::write(p, e))?;
            outputs.put(p, encoded)?;
        }
        outputs.commit()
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
