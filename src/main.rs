//! The `pantilt` binary. It parses the command line once (`cli::args`), turns it and the
//! environment into the library's typed options, calls the library, and prints errors with
//! their causes and a hint that names the flag to change. Everything that speaks the command
//! line — clap, progress bars, signals, environment variables — lives in `src/cli/`.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
