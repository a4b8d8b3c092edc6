//! Values written as text — on a command line, in a binding's keyword, in a fuzz target —
//! parsed one way for all of them: three numbers, a size, a delimiter character.

use glam::DVec3;

/// `X,Y,Z`: three comma-separated finite numbers (a camera's eye, look-at point, up).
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

/// `WIDTHxHEIGHT`: two whole numbers of at least 1 (an image size, a grid).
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

/// A delimiter or decimal mark: one character, or `tab` or `space`.
pub fn parse_text_char(s: &str) -> Result<char, String> {
    match s {
        "tab" | "\\t" => Ok('\t'),
        "space" | " " => Ok(' '),
        _ => {
            let mut c = s.chars();
            match (c.next(), c.next()) {
                (Some(ch), None) => Ok(ch),
                _ => Err(format!("'{s}' is not one character (or tab, space)")),
            }
        }
    }
}
