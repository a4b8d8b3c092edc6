//! Fuzzing every parser: text scans, raw layouts and records, rig files, and the CLI's values
//! (`--size`, `--eye`, `--columns`, `--layout`). Each target takes arbitrary bytes and must
//! return a result or an error with its location — never panic.
//!
//! `replay_corpus` runs every file of `tests/corpus/<target>/` in `cargo test`. `fuzz`
//! (ignored by default; CI runs it with `--ignored`) mutates the corpus at random for
//! `PANTILT_FUZZ_SECONDS` per target (default 15) and saves any crashing input to
//! `target/tmp/fuzz-crashes/`, printing it. It is mutation fuzzing without coverage feedback
//! (`cargo fuzz` needs a nightly toolchain, which this project does not assume).

mod common;

use std::io::Cursor;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use pantilt::io::{self, Chunk, Columns, InputFormat, InputOptions, Layout};
use pantilt::{KernelParams, Rig};
use rand::Rng;

/// The command line's own value parsers (`--eye`, `--size`), from the binary's source.
#[path = "../src/cli/values.rs"]
#[allow(dead_code)]
mod values;

fn main() {
    common::main(vec![
        common::cpu("replay_corpus", replay_corpus),
        common::ignored("fuzz", fuzz),
    ]);
}

type Target = fn(&[u8]);

/// A text scan, read to the end in small chunks. Errors must name the input and a line that
/// exists.
fn text(bytes: &[u8]) {
    let lines = bytes.split(|&b| b == b'\n').count() as u64;
    let opts = InputOptions {
        format: Some(InputFormat::Text),
        ..Default::default()
    };
    let input = io::input(Box::new(Cursor::new(bytes.to_vec())));
    let result = io::source_from(input, Path::new("fuzz.csv"), &opts).and_then(|mut s| {
        let mut chunk = Chunk::default();
        let mut n = 0;
        while s.read_chunk(&mut chunk, 3)? > 0 {
            n += chunk.samples.len();
            if let Some(i) = &chunk.intensity {
                assert_eq!(i.len(), chunk.samples.len(), "one intensity per sample");
            }
        }
        Ok(n)
    });
    if let Err(e) = result {
        let msg = e.to_string();
        assert!(msg.starts_with("fuzz.csv"), "error without the file: {msg}");
        if let pantilt::Error::Text { line, .. } = e {
            assert!(line >= 1 && line <= lines, "line {line} of {lines}");
        }
    }
}

/// A layout spec on the first line, then raw records. A whole number of records reads in
/// full; anything else is a stray-bytes error at the right offset.
fn raw(bytes: &[u8]) {
    let split = bytes
        .iter()
        .position(|&b| b == b'\n')
        .unwrap_or(bytes.len());
    let spec = String::from_utf8_lossy(&bytes[..split]);
    let data = bytes.get(split + 1..).unwrap_or(&[]).to_vec();
    let Ok(layout) = spec.parse::<Layout>() else {
        return;
    };
    let len = layout.record_len();
    let opts = InputOptions {
        layout: Some(layout),
        ..Default::default()
    };
    let input = io::input(Box::new(Cursor::new(data.clone())));
    let mut source = io::source_from(input, Path::new("fuzz.bin"), &opts).unwrap();
    let mut chunk = Chunk::default();
    let mut n = 0;
    loop {
        match source.read_chunk(&mut chunk, 2) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(pantilt::Error::StrayBytes { offset, stray, .. }) => {
                assert_eq!(stray, data.len() % len);
                assert_eq!(offset as usize, data.len() - stray);
                return;
            }
            Err(e) => panic!("unexpected error {e}"),
        }
    }
    assert_eq!(data.len() % len, 0);
    assert_eq!(n, data.len() / len);
}

/// A rig file: parses to a rig that validates, or an error naming the file.
fn rig(bytes: &[u8]) {
    let text = String::from_utf8_lossy(bytes);
    match Rig::from_toml(&text, Path::new("fuzz.toml")) {
        Ok(r) => {
            r.validate().unwrap();
            let _ = KernelParams::new(&r);
        }
        Err(e) => assert!(e.to_string().starts_with("rig file 'fuzz.toml'"), "{e}"),
    }
}

/// CLI values, one per line as `name value`.
fn cli(bytes: &[u8]) {
    for line in String::from_utf8_lossy(bytes).lines() {
        let (name, value) = line.split_once(' ').unwrap_or((line, ""));
        match name {
            "size" => {
                if let Ok((w, h)) = values::parse_size(value) {
                    assert!(w > 0 && h > 0);
                }
            }
            "eye" | "look" => {
                if let Ok(v) = values::parse_vec3(value) {
                    assert!(v.is_finite());
                }
            }
            "columns" => {
                let _ = value.parse::<Columns>();
            }
            _ => {
                let _ = value.parse::<Layout>();
            }
        }
    }
}

const TARGETS: [(&str, Target); 4] = [("text", text), ("raw", raw), ("rig", rig), ("cli", cli)];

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

/// Runs one input; on a panic, saves it and fails with it shown.
fn run(target: &str, f: Target, input: &[u8]) {
    if catch_unwind(AssertUnwindSafe(|| f(input))).is_err() {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-crashes");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{target}-{:016x}", fxhash(input)));
        std::fs::write(&path, input).unwrap();
        panic!(
            "{target} panicked on {:?} (saved to {})",
            String::from_utf8_lossy(input),
            path.display()
        );
    }
}

fn fxhash(b: &[u8]) -> u64 {
    b.iter().fold(0xcbf29ce484222325u64, |h, &x| {
        (h ^ x as u64).wrapping_mul(0x100000001b3)
    })
}

fn replay_corpus() {
    for (name, f) in TARGETS {
        let files = corpus(name);
        assert!(!files.is_empty(), "tests/corpus/{name} is empty");
        for (_, bytes) in files {
            run(name, f, &bytes);
        }
    }
}

/// Tokens that parsers trip on.
const TOKENS: &[&[u8]] = &[
    b",",
    b"\t",
    b";",
    b" ",
    b"\n",
    b"\r\n",
    b"#",
    b"nan",
    b"inf",
    b"-0",
    b"1e39",
    b"-1e-45",
    b"99999999999999999999",
    b"\xff",
    b"\xe2\x82",
    b"pan",
    b"tilt",
    b"distance",
    b"strength",
    b"[",
    b"]",
    b"=",
    b"\"",
    b"x",
    b":",
    b"u16",
    b"f64",
    b"skip",
    b"0",
    b"\x00",
];

fn mutate(rng: &mut rand::rngs::StdRng, seed: &[u8], pool: &[(PathBuf, Vec<u8>)]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..8) {
        let at = if b.is_empty() {
            0
        } else {
            rng.random_range(0..=b.len())
        };
        match rng.random_range(0..6) {
            0 if !b.is_empty() => {
                let i = rng.random_range(0..b.len());
                b[i] ^= 1 << rng.random_range(0..8);
            }
            1 => {
                let t = TOKENS[rng.random_range(0..TOKENS.len())];
                b.splice(at..at, t.iter().copied());
            }
            2 if at < b.len() => {
                let end = rng.random_range(at..=b.len().min(at + 16));
                b.drain(at..end);
            }
            3 => {
                let other = &pool[rng.random_range(0..pool.len())].1;
                if !other.is_empty() {
                    let from = rng.random_range(0..other.len());
                    let to = rng.random_range(from..=other.len());
                    b.splice(at..at, other[from..to].iter().copied());
                }
            }
            4 => b.insert(at, rng.random()),
            _ => {
                if at < b.len() {
                    let piece = b[at..].to_vec();
                    b.extend_from_slice(&piece[..piece.len().min(32)]);
                }
            }
        }
    }
    b
}

fn fuzz() {
    let secs: u64 = std::env::var("PANTILT_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(15);
    let (mut rng, _) = common::rng("fuzz");
    for (name, f) in TARGETS {
        let pool = corpus(name);
        let start = Instant::now();
        let mut runs = 0u64;
        while start.elapsed() < Duration::from_secs(secs) {
            let seed = &pool[rng.random_range(0..pool.len())].1;
            let input = mutate(&mut rng, seed, &pool);
            run(name, f, &input);
            runs += 1;
        }
        eprintln!("fuzz {name}: {runs} inputs in {secs} s, no crash");
    }
}
