//! The fuzz targets: each takes arbitrary bytes and must return a result or an error that
//! names its input and a place that exists — never panic. Shared by the libFuzzer
//! targets (`fuzz/fuzz_targets/`, coverage-guided: `scripts/fuzz`) and `tests/fuzz.rs`, which replays the corpus in
//! `cargo test` on stable.

use std::io::Cursor;
use std::path::Path;

use pantilt::hooks::{chunk_columns, rig_from_reader, KernelParams};
use pantilt::{
    parse_size, parse_text_char, parse_vec3, BadLines, Chunk, Columns, Filter, InputFormat,
    InputOptions, KeyColumn, Layout, Source,
};

/// A fuzz target.
pub type Target = fn(&[u8]);

/// Every target, by name (its corpus is `tests/corpus/<name>/`).
pub const TARGETS: [(&str, Target); 4] = [("text", text), ("raw", raw), ("rig", rig), ("cli", cli)];

/// Reading options from a first line of `@` words: `@skip` (skip bad lines), `@runlike`,
/// `@key=COLUMN`, `@where=COLUMN=VALUE`, `@delim=C`, `@dec=C`; the rest is the input.
fn options(bytes: &[u8]) -> (InputOptions, &[u8]) {
    let mut opts = InputOptions::default();
    if bytes.first() != Some(&b'@') {
        return (opts, bytes);
    }
    let end = bytes
        .iter()
        .position(|&b| b == b'\n')
        .unwrap_or(bytes.len());
    for word in String::from_utf8_lossy(&bytes[..end]).split_whitespace() {
        let (name, value) = word.split_once('=').unwrap_or((word, ""));
        match name {
            "@skip" => opts.bad_lines = BadLines::Skip,
            "@warn" => opts.bad_lines = BadLines::Warn,
            "@runlike" => opts.key_column = KeyColumn::RunLike,
            "@key" => opts.key_column = KeyColumn::Named(value.to_owned()),
            "@where" => opts.filters.extend(value.parse::<Filter>()),
            "@delim" => opts.delimiter = value.chars().next(),
            "@dec" => opts.decimal = value.chars().next(),
            "@columns" => opts.columns = value.parse::<Columns>().ok(),
            "@layout" => opts.layout = value.parse::<Layout>().ok(),
            _ => {}
        }
    }
    (opts, bytes.get(end + 1..).unwrap_or(&[]))
}

/// Reads a source to the end in chunks of 3; checks what every chunk must hold. Returns the
/// samples read.
fn read_all(source: &mut Source) -> pantilt::Result<usize> {
    let mut chunk = Chunk::default();
    let mut n = 0;
    let mut last_line = 0;
    while source.read_chunk(&mut chunk, 3)? > 0 {
        let len = chunk.samples.len();
        n += len;
        for (what, got) in chunk_columns(&chunk) {
            assert!(got.is_none_or(|g| g == len), "one {what} per sample");
        }
        for &line in chunk.lines.iter().flatten() {
            assert!(line > last_line, "lines in order");
            last_line = line;
        }
    }
    Ok(n)
}

/// A text scan (with options from an `@` line), read to the end in small chunks. Errors name
/// the input and a line that exists; what is skipped is counted, never more than there are
/// lines.
pub fn text(bytes: &[u8]) {
    let (mut opts, bytes) = options(bytes);
    opts.format = Some(InputFormat::Text);
    opts.layout = None;
    let lines = bytes.split(|&b| b == b'\n' || b == b'\r').count() as u64;
    let input = Cursor::new(bytes.to_vec());
    let result = Source::from_reader(input, Path::new("fuzz.csv"), &opts).and_then(|mut s| {
        let n = read_all(&mut s)?;
        let r = s.report();
        assert!(
            n as u64 + r.bad_lines + r.repeated_headers + r.unselected <= lines,
            "{n} samples and {r:?} in {lines} lines"
        );
        assert!(r.bad_line_examples.len() as u64 <= r.bad_lines);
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

/// A layout spec on the first line (or an `@` line of options with `@layout=...`), then raw
/// records. A whole number of records reads in full, less the records the filters leave out;
/// anything else is a stray-bytes error at the right offset.
pub fn raw(bytes: &[u8]) {
    let (mut opts, data) = if bytes.first() == Some(&b'@') {
        options(bytes)
    } else {
        let end = bytes
            .iter()
            .position(|&b| b == b'\n')
            .unwrap_or(bytes.len());
        let spec = String::from_utf8_lossy(&bytes[..end]);
        let opts = InputOptions {
            layout: spec.parse::<Layout>().ok(),
            ..InputOptions::default()
        };
        (opts, bytes.get(end + 1..).unwrap_or(&[]))
    };
    let Some(layout) = &opts.layout else { return };
    let len = layout.record_len();
    opts.format = Some(InputFormat::Raw);
    let input = Cursor::new(data.to_vec());
    let mut source = match Source::from_reader(input, Path::new("fuzz.bin"), &opts) {
        Ok(s) => s,
        // A filter or key naming no field of the layout.
        Err(pantilt::Error::Layout(_)) => return,
        Err(e) => panic!("unexpected error {e}"),
    };
    match read_all(&mut source) {
        Ok(n) => {
            assert_eq!(data.len() % len, 0);
            let r = source.report();
            assert_eq!(
                n as u64 + r.unselected + r.bad_lines,
                (data.len() / len) as u64
            );
        }
        Err(pantilt::Error::Raw {
            source: pantilt::RawError::StrayBytes { offset, stray, .. },
            ..
        }) => {
            assert_eq!(stray, data.len() % len);
            assert_eq!(offset as usize, data.len() - stray);
        }
        Err(pantilt::Error::Raw {
            source: pantilt::RawError::BeyondF32 { offset, .. },
            ..
        }) => {
            assert!(opts.bad_lines == BadLines::Fail);
            assert_eq!(offset as usize % len, 0);
            assert!((offset as usize) < data.len());
        }
        Err(e) => panic!("unexpected error {e}"),
    }
}

/// A rig file, read through the bounded reader every rig file goes through: parses to a rig
/// that validates and whose kernel constants are all finite, or an error naming the file.
pub fn rig(bytes: &[u8]) {
    match rig_from_reader(Cursor::new(bytes.to_vec()), Path::new("fuzz.toml")) {
        Ok(r) => {
            r.validate().unwrap();
            let k = KernelParams::new(&r);
            let rows = [
                k.pose_x,
                k.pose_y,
                k.pose_z,
                k.pan_translation,
                k.tilt_translation,
            ];
            assert!(rows.iter().flatten().all(|v| v.is_finite()), "{r:?}");
            let scalars = [
                k.pan_scale,
                k.tilt_scale,
                k.pan_offset,
                k.tilt_offset,
                k.distance_offset,
            ];
            assert!(scalars.iter().all(|v| v.is_finite()), "{r:?}");
        }
        Err(e) => assert!(e.to_string().starts_with("rig file 'fuzz.toml'"), "{e}"),
    }
}

/// CLI values, one per line as `name value`.
pub fn cli(bytes: &[u8]) {
    for line in String::from_utf8_lossy(bytes).lines() {
        let (name, value) = line.split_once(' ').unwrap_or((line, ""));
        match name {
            "size" => {
                if let Ok((w, h)) = parse_size(value) {
                    assert!(w > 0 && h > 0);
                }
            }
            "eye" | "look" => {
                if let Ok(v) = parse_vec3(value) {
                    assert!(v.is_finite());
                }
            }
            "columns" => {
                let _ = value.parse::<Columns>();
            }
            "where" => {
                if let Ok(f) = value.parse::<Filter>() {
                    assert!(!f.column.is_empty());
                }
            }
            "char" => {
                let _ = parse_text_char(value);
            }
            "bad" => {
                if let Ok(b) = value.parse::<BadLines>() {
                    assert_eq!(b.name(), value);
                }
            }
            _ => {
                let _ = value.parse::<Layout>();
            }
        }
    }
}
