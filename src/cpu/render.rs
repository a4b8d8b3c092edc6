//! The depth render on the CPU: twin of `shaders/render_main.wgsl`, the same operations in
//! the same order, with the same `fetch_min` on the f32 bits of each pixel's depth, and the
//! same validity test (`KernelParams::limits`) as every other path.

use std::sync::atomic::{AtomicU32, Ordering};

use rayon::prelude::*;

use crate::camera::CameraParams;
use crate::cpu::transform::{transform_classify_serial, CpuKernel};
use crate::kernel::KernelParams;
use crate::sample::{Point, Sample};

/// A depth buffer's "nothing here": above the bits of every finite positive f32.
pub const EMPTY: u32 = u32::MAX;

/// Samples per task.
const TASK: usize = 16 * 1024;

fn dot(a: [f32; 3], b: &[f32; 4]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Draws the point `p` of a valid sample into `depth` (`width × height` pixels, row 0 at the
/// top).
#[inline]
pub fn render_point(p: &Point, cam: &CameraParams, depth: &[AtomicU32]) {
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

/// Draws raw samples into `depth` on all cores. Each task transforms and classifies its
/// samples with the vectorized kernel first, then projects the valid ones one by one.
pub fn render(
    kernel: CpuKernel,
    k: &KernelParams,
    cam: &CameraParams,
    samples: &[Sample],
    depth: &[AtomicU32],
) {
    samples.par_chunks(TASK).for_each_init(
        || (vec![Point::default(); TASK], vec![0u8; TASK]),
        |(points, codes), chunk| {
            let (points, codes) = (&mut points[..chunk.len()], &mut codes[..chunk.len()]);
            transform_classify_serial(kernel, k, chunk, points, codes);
            for (p, &c) in points.iter().zip(codes.iter()) {
                if c == 0 {
                    render_point(p, cam, depth);
                }
            }
        },
    );
}
