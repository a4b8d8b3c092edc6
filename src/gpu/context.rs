//! The GPU context: the adapter is chosen from the environment (`WGPU_BACKEND`,
//! `WGPU_ADAPTER_NAME`, `WGPU_POWER_PREF`), the device takes the adapter's full limits, and
//! every pipeline is built here once.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::error::{Error, Result};
use crate::gpu::depth::DepthPipeline;
use crate::gpu::transform::TransformPipeline;

/// How long one GPU wait may take before pantilt calls the device hung. A chunk takes well
/// under a second even on lavapipe.
const WAIT_LIMIT: Duration = Duration::from_secs(120);

/// What to tell a user who has no adapter.
const NO_ADAPTER_HINT: &str = "install a Vulkan driver (on Debian/Ubuntu, `apt-get install \
    mesa-vulkan-drivers libvulkan1` gives the software one, lavapipe), or use --backend cpu";

/// A device and queue with every pipeline pantilt uses.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub(crate) transform: TransformPipeline,
    pub(crate) transform_packed: TransformPipeline,
    pub(crate) depth: DepthPipeline,
    /// Storage buffers can be mapped (`MAPPABLE_PRIMARY_BUFFERS` on unified memory).
    pub mapped: bool,
    /// The first uncaptured error or device loss, reported by [`Gpu::wait`].
    fault: Arc<Mutex<Option<String>>>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Gpu({})", self.describe())
    }
}

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
}

/// Every adapter wgpu can see under the current environment, described in one line each.
pub fn adapter_list() -> Vec<String> {
    let instance = instance();
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(|a| describe_info(&a.get_info()))
        .collect()
}

fn describe_info(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

impl Gpu {
    /// Opens the adapter the environment asks for: the one whose name contains
    /// `WGPU_ADAPTER_NAME` when that is set, else wgpu's high-performance choice among the
    /// backends in `WGPU_BACKEND` (all by default).
    pub fn new() -> Result<Gpu> {
        Gpu::open(&Gpu::adapter()?)
    }

    /// The adapter [`Gpu::new`] would open, without opening it (cheap: no device, no
    /// pipelines), so a caller can look at it first.
    pub fn adapter() -> Result<wgpu::Adapter> {
        pollster::block_on(pick_adapter(&instance()))
    }

    /// Why no hardware GPU can be here, when that is known without asking the graphics
    /// stack: on Linux, every hardware Vulkan driver works through a device node (`/dev/dri/
    /// renderD*` for Mesa's AMD and Intel drivers, `/dev/nvidia*` for NVIDIA's, `/dev/dxg` under
    /// WSL). With none, only software adapters can exist, and the check saves creating a
    /// Vulkan instance, which loads every installed driver (about 0.1 s and 60 MB). `None`
    /// when a GPU may be there, or when `WGPU_BACKEND` or `WGPU_ADAPTER_NAME` asks for one.
    pub fn surely_absent() -> Option<String> {
        if std::env::var_os("WGPU_BACKEND").is_some()
            || std::env::var_os("WGPU_ADAPTER_NAME").is_some()
        {
            return None;
        }
        if !cfg!(target_os = "linux") {
            return None;
        }
        let render_node = std::fs::read_dir("/dev/dri").is_ok_and(|dir| {
            dir.flatten()
                .any(|e| e.file_name().to_string_lossy().starts_with("renderD"))
        });
        let other = ["/dev/nvidiactl", "/dev/nvidia0", "/dev/dxg"];
        if render_node || other.iter().any(|p| std::path::Path::new(p).exists()) {
            return None;
        }
        Some(
            "no GPU device node on this machine (/dev/dri/renderD*, /dev/nvidia*, /dev/dxg)".into(),
        )
    }

    /// Whether an adapter is a hardware GPU (not lavapipe or another CPU implementation).
    pub fn is_hardware_adapter(info: &wgpu::AdapterInfo) -> bool {
        !matches!(
            info.device_type,
            wgpu::DeviceType::Cpu | wgpu::DeviceType::Other
        )
    }

    /// Opens a device on `adapter` and builds every pipeline.
    pub fn open(adapter: &wgpu::Adapter) -> Result<Gpu> {
        Gpu::open_with(
            adapter,
            std::env::var_os("PANTILT_NO_MAPPED_BUFFERS").is_none(),
        )
    }

    /// [`Gpu::open`], using mapped storage buffers only if `mapped_buffers` allows it (tests
    /// reach the staging path that discrete GPUs take this way).
    pub fn open_with(adapter: &wgpu::Adapter, mapped_buffers: bool) -> Result<Gpu> {
        let info = adapter.get_info();
        // On unified memory (CPU adapters, integrated GPUs) storage buffers can be mapped
        // directly, which saves a staging copy each way.
        let unified = matches!(
            info.device_type,
            wgpu::DeviceType::Cpu | wgpu::DeviceType::IntegratedGpu
        );
        let mapped = unified
            && adapter
                .features()
                .contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS)
            && mapped_buffers;
        let features = if mapped {
            wgpu::Features::MAPPABLE_PRIMARY_BUFFERS
        } else {
            wgpu::Features::empty()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("pantilt"),
            required_features: features,
            // Take everything the adapter offers: the storage binding size sets the chunk size.
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| Error::NoGpu(format!("{}: cannot open the device: {e}", info.name)))?;

        let fault = Arc::new(Mutex::new(None::<String>));
        let slot = fault.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            slot.lock().unwrap().get_or_insert_with(|| e.to_string());
        }));
        let slot = fault.clone();
        device.set_device_lost_callback(move |reason, message| {
            slot.lock()
                .unwrap()
                .get_or_insert_with(|| format!("device lost ({reason:?}): {message}"));
        });

        let transform = TransformPipeline::new(&device, false);
        let transform_packed = TransformPipeline::new(&device, true);
        let depth = DepthPipeline::new(&device);
        Ok(Gpu {
            device,
            queue,
            info,
            transform,
            transform_packed,
            depth,
            mapped,
            fault,
        })
    }

    /// One line naming the adapter: name, backend, device type.
    pub fn describe(&self) -> String {
        describe_info(&self.info)
    }

    /// Whether this is a hardware GPU (not lavapipe or another CPU implementation).
    pub fn is_hardware(&self) -> bool {
        Gpu::is_hardware_adapter(&self.info)
    }

    /// Waits for all submitted work; a device error, a lost device or a hang is an error.
    pub fn wait(&self) -> Result<()> {
        self.wait_for(None)
    }

    /// Waits for the submission `index` and those before it (all work when `None`).
    pub(crate) fn wait_for(&self, index: Option<wgpu::SubmissionIndex>) -> Result<()> {
        let res = self.device.poll(wgpu::PollType::Wait {
            submission_index: index,
            timeout: Some(WAIT_LIMIT),
        });
        self.check()?;
        res.map(|_| ())
            .map_err(|e| Error::Gpu(format!("{}: {e}", self.info.name)))
    }

    /// Reports the first device error seen so far, if any.
    pub fn check(&self) -> Result<()> {
        match self.fault.lock().unwrap().clone() {
            Some(msg) => Err(Error::Gpu(msg)),
            None => Ok(()),
        }
    }

    /// Maps the first `len` bytes of `buffer` once the submission `after`, the last that
    /// used it, is done, so that work submitted since keeps running (`None`: unknown; it is
    /// mapped as soon as no submitted work uses it).
    fn map(
        &self,
        buffer: &wgpu::Buffer,
        len: usize,
        mode: wgpu::MapMode,
        after: Option<wgpu::SubmissionIndex>,
    ) -> Result<()> {
        let status = Arc::new(Mutex::new(None));
        let s = status.clone();
        buffer
            .slice(..len as u64)
            .map_async(mode, move |r| *s.lock().unwrap() = Some(r));
        match after {
            Some(index) => self.wait_for(Some(index))?,
            None => {
                // A buffer no submission uses maps at the next poll: waiting for all work
                // would stall behind whatever else is in flight.
                let _ = self.device.poll(wgpu::PollType::Poll);
                if status.lock().unwrap().is_none() {
                    self.wait()?;
                }
            }
        }
        let result = status.lock().unwrap().take();
        match result {
            Some(Ok(())) => Ok(()),
            Some(Err(e)) => Err(Error::Gpu(format!("map failed: {e}"))),
            None => Err(Error::Gpu("a buffer mapping never completed".into())),
        }
    }

    /// Copies `bytes` to the start of a storage buffer made for this context's transfers
    /// (`MAP_WRITE` when it maps buffers, else `COPY_DST`), padded with zeros to whole words;
    /// `last_use` is the submission that last read the buffer.
    pub(crate) fn upload(
        &self,
        buffer: &wgpu::Buffer,
        bytes: &[u8],
        last_use: Option<wgpu::SubmissionIndex>,
    ) -> Result<()> {
        let whole = bytes.len() / 4 * 4;
        let mut tail = [0u8; 4];
        tail[..bytes.len() - whole].copy_from_slice(&bytes[whole..]);
        let padded = bytes.len().next_multiple_of(4);
        if self.mapped {
            self.map(buffer, padded, wgpu::MapMode::Write, last_use)?;
            {
                let mut view = buffer
                    .slice(..padded as u64)
                    .get_mapped_range_mut()
                    .map_err(|e| Error::Gpu(format!("map failed: {e}")))?;
                view.slice(..whole).copy_from_slice(&bytes[..whole]);
                view.slice(whole..).copy_from_slice(&tail[..padded - whole]);
            }
            buffer.unmap();
        } else {
            if whole > 0 {
                self.queue.write_buffer(buffer, 0, &bytes[..whole]);
            }
            if padded > whole {
                self.queue.write_buffer(buffer, whole as u64, &tail);
            }
        }
        Ok(())
    }

    /// Reads `out.len()` bytes from the start of a `MAP_READ` buffer into `out`, once the
    /// submission `after` that wrote it is done (`None`: once no submitted work uses it).
    pub(crate) fn read_back(
        &self,
        buffer: &wgpu::Buffer,
        out: &mut [u8],
        after: Option<wgpu::SubmissionIndex>,
    ) -> Result<()> {
        self.map(buffer, out.len(), wgpu::MapMode::Read, after)?;
        out.copy_from_slice(
            &buffer
                .slice(..out.len() as u64)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("map failed: {e}")))?,
        );
        buffer.unmap();
        Ok(())
    }
}

async fn pick_adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter> {
    let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
    let seen = || {
        if adapters.is_empty() {
            "none".to_owned()
        } else {
            adapters
                .iter()
                .map(|a| describe_info(&a.get_info()))
                .collect::<Vec<_>>()
                .join("; ")
        }
    };
    if let Ok(want) = std::env::var("WGPU_ADAPTER_NAME") {
        let lower = want.to_lowercase();
        return adapters
            .iter()
            .find(|a| a.get_info().name.to_lowercase().contains(&lower))
            .cloned()
            .ok_or_else(|| {
                Error::NoGpu(format!(
                    "no GPU adapter's name contains WGPU_ADAPTER_NAME='{want}' (adapters: {}): \
                     unset it, or {NO_ADAPTER_HINT}",
                    seen()
                ))
            });
    }
    instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env()
                .unwrap_or(wgpu::PowerPreference::HighPerformance),
            ..Default::default()
        })
        .await
        .map_err(|e| {
            let backends = std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "all".into());
            Error::NoGpu(format!(
                "no GPU adapter found (WGPU_BACKEND={backends}; {e}): {NO_ADAPTER_HINT}"
            ))
        })
}
