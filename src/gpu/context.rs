//! The GPU context: the adapter is chosen by [`GpuOptions`], the device takes the adapter's
//! full limits, and every pipeline is built here once.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::error::{Error, Result};
use crate::gpu::depth::DepthPipeline;
use crate::gpu::transform::TransformPipeline;

/// No GPU, or a GPU that failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    /// No GPU adapter was found, or none that was asked for.
    #[error("no GPU adapter {wanted} (adapters seen: {seen})")]
    NoAdapter {
        /// What was looked for.
        wanted: String,
        /// The adapters there are, or "none".
        seen: String,
    },
    /// The GPU device could not be opened.
    #[error("{adapter}: cannot open the device")]
    OpenDevice {
        /// The adapter.
        adapter: String,
        /// wgpu's reason.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// The GPU failed while working (device lost, out of memory, validation, a hang).
    #[error("GPU error on {adapter}: {message}")]
    Failed {
        /// The adapter.
        adapter: String,
        /// What the driver or wgpu reported.
        message: String,
    },
}

/// How long one GPU wait may take before pantilt calls the device hung. A chunk takes well
/// under a second even on lavapipe.
const WAIT_LIMIT: Duration = Duration::from_secs(120);

/// Which GPU adapter to use, and how. The command line fills these from `WGPU_BACKEND`,
/// `WGPU_ADAPTER_NAME`, `WGPU_POWER_PREF` and `PANTILT_NO_MAPPED_BUFFERS`.
#[derive(Clone, Debug)]
pub struct GpuOptions {
    /// The graphics APIs to look at; `None`: all of them.
    pub backends: Option<wgpu::Backends>,
    /// Use the adapter whose name contains this (case-insensitive).
    pub adapter_name: Option<String>,
    /// wgpu's choice among adapters when no name is given; `None`: high performance.
    pub power_preference: Option<wgpu::PowerPreference>,
    /// Map storage buffers directly where memory is unified (CPU adapters, integrated GPUs),
    /// saving a staging copy each way. `false` takes the staging path a discrete GPU takes.
    pub mapped_buffers: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            backends: None,
            adapter_name: None,
            power_preference: None,
            mapped_buffers: true,
        }
    }
}

impl GpuOptions {
    fn instance(&self) -> wgpu::Instance {
        wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: self.backends.unwrap_or(wgpu::Backends::all()),
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        })
    }

    /// Whether these options ask for a particular adapter or backend.
    fn asks(&self) -> bool {
        self.backends.is_some() || self.adapter_name.is_some()
    }
}

/// A device and queue with every pipeline pantilt uses.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's description.
    pub info: wgpu::AdapterInfo,
    pub(crate) transform: TransformPipeline,
    pub(crate) transform_packed: TransformPipeline,
    pub(crate) depth: DepthPipeline,
    /// Storage buffers are mapped (`MAPPABLE_PRIMARY_BUFFERS` on unified memory).
    pub mapped: bool,
    /// The first uncaptured error or device loss, reported by [`Gpu::wait`].
    fault: Arc<Mutex<Option<String>>>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Gpu({})", self.describe())
    }
}

/// Every adapter wgpu can see with `opts`, described in one line each.
pub fn adapter_list(opts: &GpuOptions) -> Vec<String> {
    pollster::block_on(opts.instance().enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(|a| describe_info(&a.get_info()))
        .collect()
}

fn describe_info(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

impl Gpu {
    /// Opens the adapter `opts` asks for: the one whose name contains `adapter_name` when
    /// that is set, else wgpu's choice (high performance by default) among `backends`.
    pub fn new(opts: &GpuOptions) -> Result<Gpu> {
        Gpu::open(&Gpu::adapter(opts)?, opts)
    }

    /// The adapter [`Gpu::new`] would open, without opening it (cheap: no device, no
    /// pipelines), so a caller can look at it first.
    pub fn adapter(opts: &GpuOptions) -> Result<wgpu::Adapter> {
        pollster::block_on(pick_adapter(opts))
    }

    /// Why no hardware GPU can be here, when that is known without asking the graphics
    /// stack: on Linux, every hardware Vulkan driver works through a device node (`/dev/dri/
    /// renderD*` for Mesa's AMD and Intel drivers, `/dev/nvidia*` for NVIDIA's, `/dev/dxg` under
    /// WSL). With none, only software adapters can exist, and the check saves creating a
    /// Vulkan instance, which loads every installed driver (about 0.1 s and 60 MB). `None`
    /// when a GPU may be there, or when `opts` ask for a particular backend or adapter.
    pub fn surely_absent(opts: &GpuOptions) -> Option<String> {
        if opts.asks() || !cfg!(target_os = "linux") {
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
    pub fn open(adapter: &wgpu::Adapter, opts: &GpuOptions) -> Result<Gpu> {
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
            && opts.mapped_buffers;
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
        .map_err(|source| GpuError::OpenDevice {
            adapter: info.name.clone(),
            source,
        })?;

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

    pub(crate) fn error(&self, message: String) -> Error {
        GpuError::Failed {
            adapter: self.info.name.clone(),
            message,
        }
        .into()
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
        res.map(|_| ()).map_err(|e| self.error(e.to_string()))
    }

    /// Reports the first device error seen so far, if any.
    pub fn check(&self) -> Result<()> {
        match self.fault.lock().unwrap().clone() {
            Some(msg) => Err(self.error(msg)),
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
        let (done, called) = std::sync::mpsc::channel();
        buffer
            .slice(..len as u64)
            .map_async(mode, move |r| drop(done.send(r)));
        if let Some(index) = after {
            self.wait_for(Some(index))?;
        }
        // A buffer no submission uses maps at the next poll: waiting for all work would
        // stall behind whatever else is in flight. So does one whose last submission was
        // already done before the wait (a second buffer of the same piece): the wait may
        // return at once, its callback not run yet.
        let _ = self.device.poll(wgpu::PollType::Poll);
        // The callback runs in whichever thread's poll finds the mapping done: where threads
        // share this context, another thread's poll may have taken it and be about to call
        // back when our wait returns (seen on lavapipe's Vulkan: "never completed").
        let deadline = std::time::Instant::now() + WAIT_LIMIT;
        let result = loop {
            match called.try_recv() {
                Ok(r) => break Some(r),
                Err(std::sync::mpsc::TryRecvError::Disconnected) => break None,
                Err(std::sync::mpsc::TryRecvError::Empty) => {}
            }
            if std::time::Instant::now() >= deadline {
                break None;
            }
            self.wait()?;
            match called.recv_timeout(Duration::from_millis(1)) {
                Ok(r) => break Some(r),
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break None,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            }
        };
        match result {
            Some(Ok(())) => Ok(()),
            Some(Err(e)) => Err(self.error(format!("map failed: {e}"))),
            None => Err(self.error("a buffer mapping never completed".into())),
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
                    .map_err(|e| self.error(format!("map failed: {e}")))?;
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
                .map_err(|e| self.error(format!("map failed: {e}")))?,
        );
        buffer.unmap();
        Ok(())
    }
}

async fn pick_adapter(opts: &GpuOptions) -> Result<wgpu::Adapter> {
    let instance = opts.instance();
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
    if let Some(want) = &opts.adapter_name {
        let lower = want.to_lowercase();
        return adapters
            .iter()
            .find(|a| a.get_info().name.to_lowercase().contains(&lower))
            .cloned()
            .ok_or_else(|| {
                GpuError::NoAdapter {
                    wanted: format!("whose name contains '{want}'"),
                    seen: seen(),
                }
                .into()
            });
    }
    instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: opts
                .power_preference
                .unwrap_or(wgpu::PowerPreference::HighPerformance),
            ..Default::default()
        })
        .await
        .map_err(|e| {
            GpuError::NoAdapter {
                wanted: match opts.backends {
                    Some(b) => format!("for the backends {b:?} ({e})"),
                    None => format!("for any backend ({e})"),
                },
                seen: seen(),
            }
            .into()
        })
}
