//! The `pantilt` binary: parses the command line, runs the library, prints errors with their
//! causes and exits non-zero on failure.

mod cli;
mod commands;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    quiet_mesa();
    // SIGINT/SIGTERM stop a conversion at the next chunk; the unfinished output is removed.
    let _ = ctrlc::set_handler(|| {
        pantilt::pipeline::STOP.store(true, std::sync::atomic::Ordering::Relaxed)
    });
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pantilt: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Mesa prints "XDG_RUNTIME_DIR is invalid or not set" for every Vulkan instance when the
/// variable is missing; a private 0700 folder silences it. Done first, while single-threaded.
fn quiet_mesa() {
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
