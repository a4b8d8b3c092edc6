//! The fuzz corpus replayed on stable: every file of `tests/corpus/<target>/` through its
//! target (`tests/fuzz_targets/`): text scans (with reading options from an `@` line), raw
//! layouts and records, rig files, and the CLI's values. Each must return a result or an error
//! with its location, never panic. The coverage-guided fuzzing itself is `scripts/fuzz
//! [SECONDS]` (`fuzz/`, libFuzzer), which CI runs for a bounded time a target; inputs worth
//! keeping go into `tests/corpus/`.

use crate::common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

#[path = "fuzz_targets/mod.rs"]
mod fuzz_targets;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![common::cpu("replay_corpus", replay_corpus)]
}

fn corpus(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/corpus")
        .join(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| (p.clone(), std::fs::read(p).unwrap()))
        .collect()
}

fn replay_corpus() {
    let mut failures = Vec::new();
    for (name, f) in fuzz_targets::TARGETS {
        let files = corpus(name);
        assert!(!files.is_empty(), "tests/corpus/{name} is empty");
        for (path, bytes) in files {
            if catch_unwind(AssertUnwindSafe(|| f(&bytes))).is_err() {
                failures.push(path.display().to_string());
            }
        }
    }
    assert!(failures.is_empty(), "panicked on {failures:?}");
}
