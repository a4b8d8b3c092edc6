//! Depth renders: raw samples drawn through a [`Camera`] on the GPU or the CPU into a
//! [`DepthImage`]. Both keep the nearest depth per pixel and the samples every other path
//! keeps; the GPU transforms, projects and depth-tests on the device, and only the finished
//! image comes back.

use crate::backend::Backend;
use crate::camera::{Camera, CameraParams};
use crate::cancel::Cancel;
use crate::convert::Station;
use crate::cpu::render::CpuDepth;
use crate::depth_image::DepthImage;
use crate::error::Result;
use crate::gpu::GpuDepth;
use crate::io::source::{InputOptions, Source};
use crate::kernel::KernelParams;
use crate::rig::Rig;
use crate::sample::{Sample, Sweep, SweepTracker};
use crate::stream::{Chunks, InputSummary, DEFAULT_CHUNK};

/// Draws samples into a depth image, where a backend runs: on its GPU, or on the CPU.
pub struct Renderer {
    k: KernelParams,
    cam: CameraParams,
    target: Target,
    /// Follows the servos' sweeps over the samples drawn, where they have backlash.
    sweeps: Option<SweepTracker>,
}

enum Target {
    Cpu(CpuDepth),
    Gpu(Box<GpuDepth>),
}

impl Renderer {
    /// An empty image for `camera`, of samples from `rig`, drawn where `backend` runs.
    pub fn new(backend: &Backend, camera: &Camera, rig: &Rig) -> Result<Renderer> {
        let cam = camera.params()?;
        let target = match (backend.gpu_context(), backend.cpu_kernel()) {
            (Some(gpu), _) => Target::Gpu(Box::new(GpuDepth::new(gpu.clone(), &cam)?)),
            (None, kernel) => Target::Cpu(CpuDepth::new(kernel.unwrap_or_default(), &cam)),
        };
        Ok(Renderer {
            k: KernelParams::new(rig),
            cam,
            target,
            sweeps: rig.has_backlash().then(SweepTracker::default),
        })
    }

    /// Draws raw samples (invalid ones are skipped, as a conversion drops them).
    ///
    /// ```
    /// use pantilt::{Backend, Camera, DVec3, Renderer, Rig, Sample};
    ///
    /// // A wall 2 m ahead, seen from the scanner: the centre pixel is 2 m deep.
    /// let samples: Vec<Sample> = (-10..=10)
    ///     .flat_map(|p| (-10..=10).map(move |t| (p as f32, t as f32)))
    ///     .map(|(p, t)| Sample::new(2.0 / (p.to_radians().cos() * t.to_radians().cos()), p, t))
    ///     .collect();
    /// let camera = Camera::looking(DVec3::ZERO, DVec3::X, 64, 48);
    /// let mut renderer = Renderer::new(&Backend::cpu(), &camera, &Rig::default())?;
    /// renderer.draw(&samples)?;
    /// let image = renderer.finish()?;
    /// assert!((image.at(32, 24) - 2.0).abs() < 1e-4);
    /// # Ok::<(), pantilt::Error>(())
    /// ```
    ///
    /// The samples of successive calls are one capture, in order: with servo backlash each
    /// sample's angles depend on the ones before it.
    pub fn draw(&mut self, samples: &[Sample]) -> Result<()> {
        let sweeps: Option<Vec<Sweep>> = self
            .sweeps
            .as_mut()
            .map(|t| samples.iter().map(|s| t.next(s.pan, s.tilt)).collect());
        self.draw_swept(samples, sweeps.as_deref())
    }

    /// Draws samples with their sweeps as their reader gave them.
    pub(crate) fn draw_swept(
        &mut self,
        samples: &[Sample],
        sweeps: Option<&[Sweep]>,
    ) -> Result<()> {
        match &mut self.target {
            Target::Cpu(depth) => {
                depth.draw_swept(&self.k, samples, sweeps);
                Ok(())
            }
            Target::Gpu(stage) => stage.draw_swept(&self.k, samples, sweeps),
        }
    }

    /// The finished image, unless `cancel` was cancelled meanwhile.
    fn finish_cancellable(self, cancel: &Cancel) -> Result<DepthImage> {
        cancel.check()?;
        let image = self.finish()?;
        cancel.check()?;
        Ok(image)
    }

    /// The finished image.
    pub fn finish(self) -> Result<DepthImage> {
        let (w, h) = (self.cam.width, self.cam.height);
        match self.target {
            Target::Cpu(depth) => Ok(DepthImage::from_bits(w, h, depth.finish())),
            Target::Gpu(stage) => Ok(DepthImage::from_bits(w, h, stage.finish()?)),
        }
    }
}

/// Renders everything `source` yields through `camera`, where `backend` runs; also says what
/// was read (bad lines skipped, the units).
pub fn render(
    mut source: Source,
    rig: &Rig,
    camera: &Camera,
    backend: &Backend,
    cancel: &Cancel,
) -> Result<(DepthImage, InputSummary)> {
    if let Some(map) = source.0.mapped()? {
        // A large file of samples as stored: drawn in place, without a copy.
        let (rig, units) = rig
            .units_for(&Default::default(), source.path())
            .map_err(crate::Error::Rig)?;
        let mut renderer = Renderer::new(backend, camera, &rig)?;
        for part in map.samples().chunks(4 * DEFAULT_CHUNK) {
            cancel.check()?;
            renderer.draw(part)?;
        }
        let summary = InputSummary {
            samples: map.samples().len() as u64,
            units: Some(units),
            ..InputSummary::default()
        };
        return Ok((renderer.finish_cancellable(cancel)?, summary));
    }
    let source = if rig.has_backlash() {
        source.with_sweeps()
    } else {
        source
    };
    let mut chunks = Chunks::new(source, DEFAULT_CHUNK, cancel);
    let (rig, _) = chunks.rig_for(rig)?;
    let mut renderer = Renderer::new(backend, camera, &rig)?;
    while let Some((chunk, _)) = chunks.next_chunk()? {
        renderer.draw_swept(&chunk.samples, chunk.sweeps())?;
        chunks.recycle(chunk);
    }
    Ok((renderer.finish_cancellable(cancel)?, chunks.summary()))
}

/// Renders several stations (a site's: each scan with its own rig, pose and read options, or
/// `input` where it has none) into one image: the nearest point of any station wins each
/// pixel, as one depth buffer would have it. Also says what was read of each.
pub fn render_stations(
    stations: &[Station],
    input: &InputOptions,
    camera: &Camera,
    backend: &Backend,
    cancel: &Cancel,
) -> Result<(DepthImage, Vec<InputSummary>)> {
    let mut merged: Option<DepthImage> = None;
    let mut reads = Vec::with_capacity(stations.len());
    for s in stations {
        let source = Source::open_for(&s.path, s.input.as_ref().unwrap_or(input), &s.rig)?;
        let (image, read) = render(source, &s.rig, camera, backend, cancel)?;
        reads.push(read);
        merged = Some(match merged {
            None => image,
            Some(mut m) => {
                for (a, b) in m.metres.iter_mut().zip(&image.metres) {
                    if *b > 0.0 && (*a == 0.0 || *b < *a) {
                        *a = *b;
                    }
                }
                m
            }
        });
    }
    let image = merged.unwrap_or_else(|| DepthImage {
        width: camera.width,
        height: camera.height,
        metres: vec![0.0; camera.width as usize * camera.height as usize],
    });
    Ok((image, reads))
}
