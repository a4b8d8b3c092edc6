//! The progress bar of long runs, on stderr when it is a terminal.

use std::io::IsTerminal;
use std::path::Path;
use std::sync::Arc;

use indicatif::{ProgressBar, ProgressStyle};
use pantilt::{Progress, ProgressFn};

/// A bar for reading `input` (by bytes when its size is known, else a spinner), and the
/// library's progress callback that moves it; `None` when quiet or not on a terminal.
pub fn bar(input: &Path, quiet: bool) -> Option<(ProgressBar, ProgressFn)> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = match pantilt::input_size(input) {
        Some(size) => ProgressBar::new(size).with_style(
            ProgressStyle::with_template(
                "{bar:40} {bytes}/{total_bytes} {msg} ({elapsed}, {eta} left)",
            )
            .unwrap(),
        ),
        None => ProgressBar::new_spinner().with_style(
            ProgressStyle::with_template("{spinner} {bytes} read, {msg} ({elapsed})").unwrap(),
        ),
    };
    let moved = bar.clone();
    let report: ProgressFn = Arc::new(move |p: Progress| {
        moved.set_position(p.bytes);
        moved.set_message(format!("{} samples", p.samples));
    });
    Some((bar, report))
}

/// The fit's rounds on a bar made by [`bar`]: its message says where the fit is.
pub fn rounds(bar: &ProgressBar) -> pantilt::FitProgress {
    let bar = bar.clone();
    Arc::new(move |done: usize, of: usize| {
        bar.set_message(if done < of {
            format!("read; fitting, round {} of {of}", done + 1)
        } else {
            "fitted".to_owned()
        });
    })
}
