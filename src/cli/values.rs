//! Parsers of the command line's values that the library has no type for (`--eye`, `--size`).
//! Self-contained: `tests/fuzz.rs` includes this file to fuzz them.

use pantilt::DVec3;

/// Parses `X,Y,Z`: three comma-separated finite numbers (`--eye`, `--look-at`, `--up`).
pub fn parse_vec3(s: &str) -> Result<DVec3, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not three numbers X,Y,Z"))?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(DVec3::new(x, y, z)),
        _ => Err(format!("'{s}' is not three finite numbers X,Y,Z")),
    }
}

/// Parses `WIDTHxHEIGHT` (`--size`).
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let err = || format!("'{s}' is not WIDTHxHEIGHT (e.g. 640x480)");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(err)?;
    let (w, h) = (
        w.trim().parse::<u32>().map_err(|_| err())?,
        h.trim().parse::<u32>().map_err(|_| err())?,
    );
    if w == 0 || h == 0 {
        return Err(format!("'{s}': width and height must be at least 1"));
    }
    Ok((w, h))
}
