//! The depth render on the CPU: twin of `shaders/render_main.wgsl`, the same operations in
//! the same order, with the same `fetch_min` on the f32 bits of each pixel's depth.

use std::sync::atomic::{AtomicU32, Ordering};

use rayon::prelude::*;

use crate::camera::CameraParams;
use crate::cpu::fast::{self, transform_sample};
use crate::types::{Point, Sample, TransformParams};

/// A depth buffer's "nothing here": above the bits of every finite positive f32.
pub const EMPTY: u32 = u32::MAX;

fn is_finite(x: f32) -> bool {
    (x.to_bits() & 0x7f80_0000) != 0x7f80_0000
}

/// The f32 twin of `Rig::classify`: finite, a return, angles and distance within limits.
#[inline]
pub fn valid_sample(
    d_raw: f32,
    pan: f32,
    tilt: f32,
    k: &TransformParams,
    cam: &CameraParams,
) -> bool {
    if !(is_finite(d_raw) && is_finite(pan) && is_finite(tilt)) || d_raw <= 0.0 {
        return false;
    }
    let d = d_raw * k.distance_scale + k.distance_offset;
    let a = (k.pan_scale * pan + k.pan_offset).abs() * k.rad_per_unit;
    let b = (k.tilt_scale * tilt + k.tilt_offset).abs() * k.rad_per_unit;
    a <= cam.max_angle && b <= cam.max_angle && d >= cam.min_range && d <= cam.max_range
}

fn dot(a: [f32; 3], b: &[f32; 4]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Draws one raw sample into `depth` (`width × height` pixels, row 0 at the top).
#[inline]
pub fn render_sample(s: &Sample, k: &TransformParams, cam: &CameraParams, depth: &[AtomicU32]) {
    render_point(
        s,
        &transform_sample(s.distance, s.pan, s.tilt, k),
        k,
        cam,
        depth,
    )
}

/// Draws the sample `s` whose point `p` is already computed (by the same transform).
#[inline]
fn render_point(
    s: &Sample,
    p: &Point,
    k: &TransformParams,
    cam: &CameraParams,
    depth: &[AtomicU32],
) {
    if !valid_sample(s.distance, s.pan, s.tilt, k, cam) {
        return;
    }
    let v = [p.x - cam.eye[0], p.y - cam.eye[1], p.z - cam.eye[2]];
    let z = dot(v, &cam.forward);
    if !(z > cam.near && z <= cam.far) {
        return;
    }
    let u = cam.cx + cam.focal * (dot(v, &cam.right) / z);
    let w = cam.cy + cam.focal * (dot(v, &cam.down) / z);
    let reach = (cam.width + cam.height + cam.point_size) as f32;
    if u.abs() > reach || w.abs() > reach {
        return;
    }
    let half = (cam.point_size / 2) as i32;
    let col0 = u.floor() as i32 - half;
    let row0 = w.floor() as i32 - half;
    let bits = z.to_bits();
    for dy in 0..cam.point_size as i32 {
        let row = row0 + dy;
        if row < 0 || row >= cam.height as i32 {
            continue;
        }
        for dx in 0..cam.point_size as i32 {
            let col = col0 + dx;
            if col < 0 || col >= cam.width as i32 {
                continue;
            }
            depth[row as usize * cam.width as usize + col as usize]
                .fetch_min(bits, Ordering::Relaxed);
        }
    }
}

/// Draws raw samples into `depth` on all cores. Each task transforms its samples with the
/// vectorized fast path first, then projects them one by one.
pub fn render(k: &TransformParams, cam: &CameraParams, samples: &[Sample], depth: &[AtomicU32]) {
    samples.par_chunks(16 * 1024).for_each_init(
        || vec![Point::default(); 16 * 1024],
        |points, chunk| {
            let points = &mut points[..chunk.len()];
            fast::transform_serial(k, chunk, points);
            for (s, p) in chunk.iter().zip(points.iter()) {
                render_point(s, p, k, cam, depth);
            }
        },
    );
}
