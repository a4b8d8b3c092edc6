//! The command line: parse once, call the library (ripgrep/fd style).

mod adapters;
mod args;
mod bench;
mod calibrate;
mod capture;
mod convert;
mod demo;
mod env;
mod hints;
mod info;
mod inputs;
mod live;
mod progress;
mod range_image;
mod register;
mod render;
mod summary;

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Parser;

use args::{Cli, Command};
use env::Env;

/// How long a run may take to stop after SIGINT or SIGTERM before the process exits by
/// itself (a read blocked on a silent FIFO, an encoder that cannot be interrupted): well
/// inside the second the user is promised.
const STOP_WITHIN: Duration = Duration::from_millis(800);

/// The exit status of a run stopped by a signal (128 + SIGINT, as shells report it).
const INTERRUPTED: u8 = 130;

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    env::quiet_mesa();
    let env = Env::read();
    let cancel = pantilt::Cancel::new();
    // A capture's first signal ends it as the port's end would (its outputs written).
    let capturing = match &cli.command {
        Command::Capture(_) => true,
        Command::Demo(d) => d.live.is_some(),
        _ => false,
    };
    let stop = capturing.then(pantilt::Cancel::new);
    watch_signals(&cancel, stop.clone());
    let hints = hints::Context::of(&cli.command);
    let result = match cli.command {
        Command::Convert(c) => convert::run(c, &env, &cancel),
        Command::Capture(c) => capture::run(c, &env, &cancel, &stop.unwrap_or_default()),
        Command::Info(i) => info::run(i, &env, &cancel),
        Command::Render(r) => render::run(r, &env, &cancel),
        Command::RangeImage(r) => range_image::run(r, &cancel),
        Command::Calibrate(c) => calibrate::run(c, &cancel),
        Command::Register(r) => register::run(r, &cancel),
        Command::Demo(d) => demo::run(d, &env, &cancel, &stop.unwrap_or_default()),
        Command::Adapters => adapters::run(&env),
        Command::Bench(b) => bench::run(b, &env),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pantilt: error: {e:#}");
            if let Some(hint) = hints.hint(&e) {
                eprintln!("pantilt: hint: {hint}");
            }
            let interrupted = e
                .chain()
                .any(|c| matches!(c.downcast_ref(), Some(pantilt::Error::Interrupted)));
            ExitCode::from(if interrupted { INTERRUPTED } else { 1 })
        }
    }
}

/// SIGINT and SIGTERM cancel the run at its next chunk, and its unfinished outputs are
/// removed as it unwinds. Should it not have stopped within [`STOP_WITHIN`] (a read blocked
/// on a pipe that sends nothing, a PNG encoder), or on a second signal, the process removes
/// every unfinished output itself and exits. With `stop` (a capture), the first signal sets
/// it instead, and the run writes what it read, taking the time that needs; a second signal
/// cancels.
fn watch_signals(cancel: &pantilt::Cancel, stop: Option<pantilt::Cancel>) {
    static SIGNALLED: AtomicBool = AtomicBool::new(false);
    static STOPPED: AtomicBool = AtomicBool::new(false);
    let on_signal = cancel.clone();
    let _ = ctrlc::set_handler(move || {
        if let Some(stop) = &stop {
            if !STOPPED.swap(true, Ordering::SeqCst) {
                stop.cancel();
                eprintln!(
                    "\npantilt: ending the capture, writing what arrived (again to abandon it)"
                );
                return;
            }
        }
        on_signal.cancel();
        if SIGNALLED.swap(true, Ordering::SeqCst) {
            stop_now();
        }
        std::thread::spawn(|| {
            std::thread::sleep(STOP_WITHIN);
            stop_now();
        });
    });
}

fn stop_now() -> ! {
    pantilt::remove_unfinished_outputs();
    eprintln!("pantilt: error: interrupted: the output was not written");
    std::process::exit(INTERRUPTED.into())
}
