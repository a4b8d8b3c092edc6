//! The command line: parse once, call the library (ripgrep/fd style).

mod adapters;
mod args;
mod bench;
mod calibrate;
mod convert;
mod demo;
mod env;
mod hints;
mod info;
mod progress;
mod range_image;
mod render;
pub mod values;

use std::process::ExitCode;

use clap::Parser;

use args::{Cli, Command};
use env::Env;

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    env::quiet_mesa();
    let env = Env::read();
    // SIGINT/SIGTERM cancel the run at the next chunk; its unfinished output is removed.
    let cancel = pantilt::Cancel::new();
    let on_signal = cancel.clone();
    let _ = ctrlc::set_handler(move || on_signal.cancel());
    let hints = hints::Context::of(&cli.command);
    let result = match cli.command {
        Command::Convert(c) => convert::run(c, &env, &cancel),
        Command::Info(i) => info::run(i, &env, &cancel),
        Command::Render(r) => render::run(r, &env, &cancel),
        Command::RangeImage(r) => range_image::run(r, &cancel),
        Command::Calibrate(c) => calibrate::run(c, &cancel),
        Command::Demo(d) => demo::run(d, &env, &cancel),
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
            ExitCode::FAILURE
        }
    }
}
