//! What to change on the command line when the library reports an error: the library's
//! errors say what is wrong in its own terms; this names the flag.

use pantilt::{
    CameraError, ColumnsError, Error, GpuError, NamedBy, OutputOption, Quantity, RangeImageError,
    ScanError, TextError, WriteError,
};

use super::args::Command;

/// The numbers of a file of one number a line (the first 4 MiB of it; other lines skipped),
/// for [`pantilt::row_period`]; `None` for a file that cannot be read again (standard input).
fn distances_alone(path: &std::path::Path) -> Option<Vec<f64>> {
    use std::io::Read;
    let mut text = Vec::new();
    let file = std::fs::File::open(path).ok()?;
    if !file.metadata().ok()?.is_file() {
        return None;
    }
    file.take(4 << 20).read_to_end(&mut text).ok()?;
    let numbers: Vec<f64> = String::from_utf8_lossy(&text)
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect();
    Some(numbers)
}

/// What the hints need to know of the command line.
pub struct Context {
    /// `--columns` was given.
    columns: bool,
}

impl Context {
    pub fn of(command: &Command) -> Context {
        let read = match command {
            Command::Convert(c) => Some(&c.read),
            Command::Capture(c) => Some(&c.read),
            Command::Info(i) => Some(&i.input.read),
            Command::Render(r) => Some(&r.read),
            Command::RangeImage(r) => Some(&r.input.read),
            Command::Calibrate(c) => Some(&c.input.read),
            Command::Register(r) => Some(&r.read),
            _ => None,
        };
        Context {
            columns: read.is_some_and(|r| r.columns.is_some()),
        }
    }

    /// A line saying which flag to change, for errors that have one.
    pub fn hint(&self, e: &anyhow::Error) -> Option<String> {
        match e.chain().find_map(|c| c.downcast_ref::<Error>())? {
            Error::Text { source, path, .. } => self.text_hint(source, path),
            Error::Raw {
                source: pantilt::RawError::BeyondF32 { .. },
                ..
            } => Some("--on-bad-line skip (or warn) skips such records and counts them".into()),
            Error::Scan { source, .. } => scan_hint(source),
            Error::Gpu(GpuError::NoAdapter { .. } | GpuError::OpenDevice { .. }) => {
                Some(gpu_hint())
            }
            Error::Camera(c) => camera_hint(c).map(Into::into),
            Error::RangeImage(r) => range_image_hint(r),
            Error::Write { source, .. } => write_hint(source),
            _ => None,
        }
    }

    /// For a text input's error.
    fn text_hint(&self, source: &TextError, path: &std::path::Path) -> Option<String> {
        Some(match source {
            // One number a line: a log of distances alone, its angles the firmware's.
            TextError::NoHeader { line }
                if line
                    .split([',', ';', '\t', ' '])
                    .filter(|t| !t.is_empty())
                    .count()
                    == 1 =>
            {
                distances_alone_hint(path)
            }
            TextError::NoHeader { .. } => "add a header row naming the columns, or give \
                 --columns (e.g. --columns pan,tilt,distance)"
                .into(),
            // A line that --columns does not describe: every line will be alike, and
            // skipping them would write nothing.
            TextError::FieldCount {
                count,
                named_by: NamedBy::Given,
                ..
            }
            | TextError::TooFewFields {
                count,
                named_by: NamedBy::Given,
                ..
            } => format!(
                "--columns names the fields of a line by position: give {count} names, \
                 one per field (a name the transform does not use is kept aside)"
            ),
            TextError::NotANumber { .. }
            | TextError::BeyondF32 { .. }
            | TextError::TooFewFields { .. }
            | TextError::FieldCount { .. }
            | TextError::LineTooLong { .. } => {
                "a line the serial link mangled? --on-bad-line skip (or warn) skips such \
                 lines and counts them"
                    .into()
            }
            TextError::NoSuchColumn { .. } => {
                "--where and --split-by take a column the header names".into()
            }
            TextError::ColumnsDisagree { .. } => {
                "leave --columns out to use the header, or make them agree".into()
            }
            TextError::UnknownUnit {
                quantity: Quantity::Time,
                ..
            } => "a time column's unit is one of s, ms, us, ns (`time (ms)`, `millis`)".into(),
            TextError::UnknownUnit { .. } | TextError::UnitsDisagree { .. } => {
                "rename the column's unit (m, cm, mm; deg, rad), or drop it and set the \
                 unit in the rig file"
                    .into()
            }
            TextError::Columns(ColumnsError::Missing { .. }) if self.columns => {
                "--columns must name pan, tilt and distance".into()
            }
            TextError::Columns(ColumnsError::Missing { missing, .. }) if !self.columns => {
                format!(
                    "say which column holds it: --column {missing}=NAME (the header's own name; \
                     repeatable for pan, tilt and distance)"
                )
            }
            TextError::Columns(ColumnsError::NotThere { .. }) => {
                "--column ROLE=NAME takes a column's name as the header spells it, with or \
                 without its unit"
                    .into()
            }
            // Bytes that are not text where a header should be: a serial port read at
            // the wrong speed gives nothing else.
            TextError::NotText { .. } => "bytes that are not text: raw records (give \
                 --layout), or a serial port read at the wrong speed (capture's --baud must \
                 be the sketch's `Serial.begin` speed)"
                .into(),
            TextError::Columns(_) if !self.columns => {
                "rename the header's columns, or say which is which with --column ROLE=NAME".into()
            }
            _ => return None,
        })
    }
}

/// A log of one number a line: a [schedule] to give, and the row period its ranges suggest.
fn distances_alone_hint(path: &std::path::Path) -> String {
    let mut hint = "a log of distances alone? give the rig file a [schedule] of \
                    the angles the firmware steps through (docs/rig.md)"
        .to_owned();
    if let Some(p) = distances_alone(path).and_then(|d| pantilt::row_period(&d)) {
        hint += &format!(
            "; its ranges repeat every {n} samples{} (a guess from the ranges \
             alone): count = {n} for the fast axis{}",
            if p.serpentine {
                ", each row the reverse of the one before"
            } else {
                ""
            },
            if p.serpentine {
                ", serpentine = true"
            } else {
                ""
            },
            n = p.samples
        );
    }
    hint
}

/// For a scan's error (an invalid sample under --strict, a field or column it lacks).
fn scan_hint(source: &ScanError) -> Option<String> {
    Some(match source {
        ScanError::InvalidSample { .. } => "--strict stops at any invalid sample; \
             without it invalid samples are dropped and counted"
            .into(),
        ScanError::NoIntensity => "leave intensity out of --fields".into(),
        ScanError::NoSplitColumn => "--split-by takes a column the input has".into(),
        _ => return None,
    })
}

/// For no adapter: the software driver to install, or the CPU.
fn gpu_hint() -> String {
    let unset = if std::env::var_os("WGPU_ADAPTER_NAME").is_some() {
        "unset WGPU_ADAPTER_NAME, or "
    } else {
        ""
    };
    format!(
        "{unset}install a Vulkan driver (on Debian/Ubuntu, `apt-get install \
         mesa-vulkan-drivers libvulkan1` gives the software one, lavapipe), or use \
         --backend cpu"
    )
}

/// For a camera the flags describe badly.
fn camera_hint(c: &CameraError) -> Option<&'static str> {
    Some(match c {
        CameraError::NotFinite => "--eye, --look-at and --up take finite numbers",
        CameraError::NoViewDirection { .. } => "--eye equals --look-at: look elsewhere",
        CameraError::NoUp { .. } => "give --up a direction, such as 0,0,1",
        CameraError::UpParallel { .. } => "choose another --up",
        CameraError::FieldOfView { .. } => "--fov takes more than 0 and less than 180 degrees",
        CameraError::Size { .. } => "--size takes 1 to 16384 pixels a side",
        CameraError::NearFar { .. } => "--far must be above 1 mm",
        CameraError::PointSize { .. } => "--point-size takes 1 to 64 pixels",
        CameraError::TooLargeForGpu { .. } => "give a smaller --size, or --backend cpu",
        _ => return None,
    })
}

/// For a range image's grid.
fn range_image_hint(r: &RangeImageError) -> Option<String> {
    Some(match r {
        RangeImageError::NotARaster { axis, .. } => format!("give --{axis}-step"),
        RangeImageError::TooLarge { axis, .. } => format!("give a larger --{axis}-step"),
        RangeImageError::BadStep { axis, .. } => {
            format!("--{axis}-step takes degrees above 0")
        }
        _ => return None,
    })
}

/// For an output that cannot hold what was asked.
fn write_hint(source: &WriteError) -> Option<String> {
    Some(match source {
        WriteError::NanNotHeld { .. } => {
            "--keep-invalid needs a format that holds NaN points".into()
        }
        WriteError::FieldNotHeld { .. } => "leave it out of --fields".into(),
        WriteError::NotFor { option, .. } => {
            let flag = option.replace('_', "-");
            let pair = match *option {
                o if o == OutputOption::Ascii.name() => "",
                _ => " VALUE",
            };
            format!("leave --{flag}{pair} out for this output, or write a format it applies to")
        }
        WriteError::SpecialFile { .. } => "write a regular file (and copy it where it goes)".into(),
        _ => return None,
    })
}
