//! Depth images: drawing raw samples through a [`Camera`] on the GPU or the CPU, and writing
//! the result as a 16-bit millimetre PNG, a 32-bit float TIFF in metres, or a colour preview.

use std::io::Write;
use std::path::Path;
use std::sync::atomic::AtomicU32;

use crate::backend::Backend;
use crate::camera::{Camera, CameraParams};
use crate::cpu::render::{self, EMPTY};
use crate::error::{Error, Result};
use crate::gpu::GpuDepth;
use crate::io::atomic::AtomicOutput;
use crate::rig::Rig;
use crate::types::Sample;

/// A depth image: metres along the viewing axis per pixel, row 0 at the top, 0 where no point
/// fell.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub metres: Vec<f32>,
}

impl DepthImage {
    /// From a depth buffer of f32 bits ([`EMPTY`] for no point).
    pub fn from_bits(width: u32, height: u32, bits: &[u32]) -> DepthImage {
        let metres = bits
            .iter()
            .map(|&b| if b == EMPTY { 0.0 } else { f32::from_bits(b) })
            .collect();
        DepthImage {
            width,
            height,
            metres,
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
        self.metres
            .iter()
            .map(|&m| (m as f64 * 1000.0).round().clamp(0.0, 65535.0) as u16)
            .collect()
    }

    /// Writes the 16-bit grayscale PNG of millimetres.
    pub fn write_png_mm(&self, path: &Path) -> Result<()> {
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
            self.width,
            self.height,
            self.millimetres(),
        )
        .expect("one value per pixel");
        write_image(
            path,
            image::DynamicImage::ImageLuma16(img),
            image::ImageFormat::Png,
        )
    }

    /// Writes a 32-bit float grayscale TIFF of metres (0: no point).
    pub fn write_tiff(&self, path: &Path) -> Result<()> {
        let mut bytes = std::io::Cursor::new(Vec::new());
        let mut enc = tiff::encoder::TiffEncoder::new(&mut bytes)
            .map_err(|e| Error::Output(format!("{}: {e}", path.display())))?;
        enc.write_image::<tiff::encoder::colortype::Gray32Float>(
            self.width,
            self.height,
            &self.metres,
        )
        .map_err(|e| Error::Output(format!("{}: {e}", path.display())))?;
        write_bytes(path, bytes.get_ref())
    }

    /// Writes an 8-bit colour picture of the depth: turbo from near (blue) to far (red),
    /// black where there is no point.
    pub fn write_preview(&self, path: &Path) -> Result<()> {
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
        let img = image::RgbImage::from_raw(self.width, self.height, rgb).expect("3 per pixel");
        write_image(
            path,
            image::DynamicImage::ImageRgb8(img),
            image::ImageFormat::Png,
        )
    }
}

fn write_image(path: &Path, img: image::DynamicImage, format: image::ImageFormat) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, format)
        .map_err(|e| Error::Output(format!("{}: {e}", path.display())))?;
    write_bytes(path, bytes.get_ref())
}

fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut out = AtomicOutput::create(path)?;
    out.file.write_all(bytes).map_err(|e| out.err(e))?;
    out.commit()
}

/// Draws samples into a depth image, on the GPU or the CPU.
pub enum Renderer {
    Cpu {
        cam: CameraParams,
        depth: Vec<AtomicU32>,
    },
    Gpu {
        cam: CameraParams,
        stage: GpuDepth,
    },
}

impl Renderer {
    /// An empty image for `camera`, drawn where `backend` runs.
    pub fn new(backend: &Backend, camera: &Camera, rig: &Rig) -> Result<Renderer> {
        let cam = camera.params(rig)?;
        Ok(match backend.gpu() {
            Some(gpu) => Renderer::Gpu {
                cam,
                stage: GpuDepth::new(gpu.clone(), &cam)?,
            },
            None => Renderer::Cpu {
                cam,
                depth: (0..cam.width as usize * cam.height as usize)
                    .map(|_| AtomicU32::new(EMPTY))
                    .collect(),
            },
        })
    }

    /// Draws raw samples (invalid ones are skipped, as the conversion drops them).
    pub fn draw(&mut self, rig: &Rig, samples: &[Sample]) -> Result<()> {
        let k = rig.kernel_params();
        match self {
            Renderer::Cpu { cam, depth } => {
                render::render(&k, cam, samples, depth);
                Ok(())
            }
            Renderer::Gpu { stage, .. } => stage.draw(&k, samples),
        }
    }

    /// The finished image.
    pub fn finish(self) -> Result<DepthImage> {
        match self {
            Renderer::Cpu { cam, depth } => {
                let bits: Vec<u32> = depth.into_iter().map(|a| a.into_inner()).collect();
                Ok(DepthImage::from_bits(cam.width, cam.height, &bits))
            }
            Renderer::Gpu { cam, stage } => Ok(DepthImage::from_bits(
                cam.width,
                cam.height,
                &stage.finish()?,
            )),
        }
    }
}
