//! What the environment says: the GPU to use (wgpu's own variables), the CPU kernel, and Mesa's
//! runtime folder. The library takes these as typed options and reads no variable itself.

use pantilt::{CpuKernel, GpuOptions};

/// The options the environment sets.
pub struct Env {
    /// `WGPU_BACKEND` (e.g. `vulkan`, `gl`), `WGPU_ADAPTER_NAME` (part of the adapter's name),
    /// `WGPU_POWER_PREF` (`low`, `high`), and `PANTILT_NO_MAPPED_BUFFERS` (take the staging
    /// copies a discrete GPU takes, on any GPU).
    pub gpu: GpuOptions,
    /// `PANTILT_NO_FMA`: the portable CPU kernel, whose bits are the same on every machine.
    pub cpu_kernel: CpuKernel,
}

impl Env {
    pub fn read() -> Env {
        let set = |name| std::env::var_os(name).is_some();
        Env {
            gpu: GpuOptions {
                backends: wgpu::Backends::from_env(),
                adapter_name: std::env::var("WGPU_ADAPTER_NAME").ok(),
                power_preference: wgpu::PowerPreference::from_env(),
                mapped_buffers: !set("PANTILT_NO_MAPPED_BUFFERS"),
            },
            cpu_kernel: if set("PANTILT_NO_FMA") {
                CpuKernel::Portable
            } else {
                CpuKernel::Fastest
            },
        }
    }
}

/// Mesa prints "XDG_RUNTIME_DIR is invalid or not set" for every Vulkan instance when the
/// variable is missing; a private 0700 folder silences it. Done first, while single-threaded.
pub fn quiet_mesa() {
    use std::os::unix::fs::PermissionsExt;
    let valid = std::env::var_os("XDG_RUNTIME_DIR")
        .and_then(|d| std::fs::metadata(d).ok())
        .is_some_and(|m| m.is_dir() && m.permissions().mode() & 0o077 == 0);
    if !valid {
        let dir = std::env::temp_dir().join(format!("pantilt-runtime-{}", current_uid()));
        if std::fs::create_dir_all(&dir).is_ok()
            && std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).is_ok()
        {
            std::env::set_var("XDG_RUNTIME_DIR", dir);
        }
    }
}

/// The user id, as the owner of /proc/self (no libc needed).
fn current_uid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").map_or(0, |m| m.uid())
}
