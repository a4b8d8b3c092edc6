//! A site's plan for people: the stations' walls from above, each station in its colour, with
//! its position and heading drawn. Doubled walls are what a wrong pose looks like, and the
//! first thing to look for.

use image::{Rgb, RgbImage};

use super::Registration;
use crate::io::sink::WriteError;

/// Station colours (Okabe–Ito, told apart with any colour vision), repeated past eight.
const COLOURS: [[u8; 3]; 8] = [
    [0, 114, 178],
    [213, 94, 0],
    [0, 158, 115],
    [204, 121, 167],
    [230, 159, 0],
    [86, 180, 233],
    [240, 228, 66],
    [0, 0, 0],
];
const MARGIN: f64 = 0.05;

impl Registration {
    /// The plan of the site, `size` pixels on its longer side: every station's wall points
    /// (its points on vertical surfaces, so that floors and ceilings hide nothing) seen from
    /// above in the site frame, x to the right and y up, on white; each station a disc at
    /// its position with a line along its heading.
    pub fn preview(&self, size: u32) -> RgbImage {
        let size = size.max(16);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let positions = self
            .stations
            .iter()
            .map(|s| [s.pose.position[0], s.pose.position[1]]);
        let walls = self
            .stations
            .iter()
            .flat_map(|s| s.walls.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]));
        for p in walls.chain(positions) {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3) * (1.0 + 2.0 * MARGIN);
        let scale = f64::from(size) / span;
        let (w, h) = (
            (((hi[0] - lo[0]) * scale) as u32 + 2 * (MARGIN * f64::from(size)) as u32)
                .clamp(16, size),
            (((hi[1] - lo[1]) * scale) as u32 + 2 * (MARGIN * f64::from(size)) as u32)
                .clamp(16, size),
        );
        let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
        let pixel = |x: f64, y: f64| {
            (
                f64::from(w) / 2.0 + (x - centre[0]) * scale,
                f64::from(h) / 2.0 - (y - centre[1]) * scale,
            )
        };
        let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
        for (k, s) in self.stations.iter().enumerate() {
            let c = Rgb(COLOURS[k % COLOURS.len()]);
            for p in &s.walls {
                let (u, v) = pixel(f64::from(p[0]), f64::from(p[1]));
                // Two pixels a side: a single one is lost in a plan a metre wide.
                for (du, dv) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                    put(&mut img, u + du, v + dv, c);
                }
            }
        }
        let radius = (f64::from(size) / 80.0).max(3.0);
        for (k, s) in self.stations.iter().enumerate() {
            let c = Rgb(COLOURS[k % COLOURS.len()]);
            let (u, v) = pixel(s.pose.position[0], s.pose.position[1]);
            let yaw = s.pose.yaw.to_radians();
            let (du, dv) = (yaw.cos(), -yaw.sin());
            for t in 0..(radius * 4.0) as i32 {
                let t = f64::from(t);
                for o in [-0.5, 0.0, 0.5] {
                    put(
                        &mut img,
                        u + du * t - dv * o,
                        v + dv * t + du * o,
                        Rgb([0, 0, 0]),
                    );
                }
            }
            disc(&mut img, u, v, radius + 1.5, Rgb([0, 0, 0]));
            disc(&mut img, u, v, radius, c);
        }
        img
    }

    /// [`Registration::preview`] as PNG bytes.
    pub fn preview_png(&self, size: u32) -> Result<Vec<u8>, WriteError> {
        let img = self.preview(size);
        crate::io::image::rgb_png(img.width(), img.height(), img.into_raw())
    }
}

fn put(img: &mut RgbImage, u: f64, v: f64, c: Rgb<u8>) {
    if u >= 0.0 && v >= 0.0 && (u as u32) < img.width() && (v as u32) < img.height() {
        img.put_pixel(u as u32, v as u32, c);
    }
}

fn disc(img: &mut RgbImage, u: f64, v: f64, r: f64, c: Rgb<u8>) {
    let n = r.ceil() as i32;
    for dy in -n..=n {
        for dx in -n..=n {
            if f64::from(dx * dx + dy * dy) <= r * r {
                put(img, u + f64::from(dx), v + f64::from(dy), c);
            }
        }
    }
}
