//! The depth render on the CPU: twin of `shaders/render_main.wgsl`, the same operations in
//! the same order and the same validity test (`KernelParams::limits`), keeping the least f32
//! depth bits per pixel. Each worker draws into a depth buffer of its own (a plain `min`, no
//! atomic operation), and the buffers are merged by `min` at the end — the same image as one
//! shared buffer, since `min` does not care about order; an image too large for a buffer per
//! worker is drawn into one shared buffer of atomics instead.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Mutex;

use rayon::prelude::*;

use crate::camera::CameraParams;
use crate::cpu::transform::{transform_classify_serial, CpuKernel};
use crate::kernel::KernelParams;
use crate::sample::{Point, Sample, Sweep};

/// A depth buffer's "nothing here": above the bits of every finite positive f32.
pub const EMPTY: u32 = u32::MAX;

/// Samples per block: the transform's output for one block stays in the first-level cache.
const BLOCK: usize = 4096;

/// The most memory the per-worker buffers may take together.
const PRIVATE_LIMIT: usize = 256 << 20;

/// Where a pixel's depth is kept: a worker's own buffer, or the shared one.
trait DepthMin {
    /// Keeps the nearer of the pixel's depth and `bits`.
    fn min(&mut self, pixel: usize, bits: u32);
    /// Asks for the pixel's cache line ahead of its depth test (a hint: no effect on the image).
    fn prefetch(&self, pixel: usize);
}

/// Asks for the cache line at `p`.
#[inline(always)]
fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch reads nothing and faults on no address.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

impl DepthMin for [u32] {
    #[inline(always)]
    fn min(&mut self, pixel: usize, bits: u32) {
        let d = &mut self[pixel];
        *d = (*d).min(bits);
    }
    #[inline(always)]
    fn prefetch(&self, pixel: usize) {
        prefetch(self.as_ptr().wrapping_add(pixel))
    }
}

impl DepthMin for &[AtomicU32] {
    #[inline(always)]
    fn min(&mut self, pixel: usize, bits: u32) {
        self[pixel].fetch_min(bits, Ordering::Relaxed);
    }
    #[inline(always)]
    fn prefetch(&self, pixel: usize) {
        prefetch(self.as_ptr().wrapping_add(pixel))
    }
}

/// How many depth tests ahead [`scatter`] asks for a pixel's cache line: enough to cover a
/// miss to the last-level cache, where a large image's buffers live.
const AHEAD: usize = 16;

/// The depth test of points already projected (`pixels[i]` gets `bits[i]`).
#[inline(always)]
fn scatter<D: DepthMin + ?Sized>(pixels: &[u32], bits: &[u32], depth: &mut D) {
    let n = pixels.len().min(bits.len());
    let early = n.saturating_sub(AHEAD);
    for i in 0..early {
        depth.prefetch(pixels[i + AHEAD] as usize);
        depth.min(pixels[i] as usize, bits[i]);
    }
    for i in early..n {
        depth.min(pixels[i] as usize, bits[i]);
    }
}

fn dot(a: [f32; 3], b: &[f32; 4]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Draws the point `p` of a valid sample into `depth` (`width × height` pixels, row 0 at the
/// top): the shader's projection and square of `point_size` pixels.
#[inline(always)]
fn draw_point<D: DepthMin + ?Sized>(p: &Point, cam: &CameraParams, depth: &mut D) {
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
    let bits = z.to_bits();
    if cam.point_size == 1 {
        // One pixel: the common case, with the bounds as one test each.
        let (col, row) = (u.floor() as i32, w.floor() as i32);
        if (col as u32) < cam.width && (row as u32) < cam.height {
            depth.min(row as usize * cam.width as usize + col as usize, bits);
        }
        return;
    }
    let half = (cam.point_size / 2) as i32;
    let col0 = u.floor() as i32 - half;
    let row0 = w.floor() as i32 - half;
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
            depth.min(row as usize * cam.width as usize + col as usize, bits);
        }
    }
}

/// Draws `samples` into `depth` on the calling thread. With the AVX2 + FMA kernel and one
/// pixel a point, the transform, validity test, projection and depth test run eight samples
/// at a time in registers ([`avx2::draw`]); otherwise block by block through memory. The
/// arithmetic is the same in every build, so the images are.
fn draw_serial<D: DepthMin + ?Sized>(
    kernel: CpuKernel,
    k: &KernelParams,
    cam: &CameraParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    depth: &mut D,
) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn blocks_avx2<D: DepthMin + ?Sized>(
            kernel: CpuKernel,
            k: &KernelParams,
            cam: &CameraParams,
            samples: &[Sample],
            sweeps: Option<&[Sweep]>,
            depth: &mut D,
        ) {
            draw_blocks(kernel, k, cam, samples, sweeps, depth)
        }
        if kernel.fuses() && cam.point_size == 1 {
            // SAFETY: the processor has AVX2 and FMA (`fuses`).
            let done = unsafe { avx2::draw(k, cam, samples, sweeps, depth) };
            let rest = sweeps.map(|s| &s[done..]);
            // SAFETY: as above.
            return unsafe { blocks_avx2(kernel, k, cam, &samples[done..], rest, depth) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // Compiled for AVX2, so that `floor` is one instruction, not a library call.
            // SAFETY: the processor has AVX2, checked just above.
            return unsafe { blocks_avx2(kernel, k, cam, samples, sweeps, depth) };
        }
    }
    draw_blocks(kernel, k, cam, samples, sweeps, depth)
}

/// Draws block by block: the transform and validity test of a block first, then each valid
/// point.
#[inline(always)]
fn draw_blocks<D: DepthMin + ?Sized>(
    kernel: CpuKernel,
    k: &KernelParams,
    cam: &CameraParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    depth: &mut D,
) {
    let mut points = [Point::default(); BLOCK];
    let mut codes = [0u8; BLOCK];
    let mut pixels = [0u32; BLOCK];
    let mut bits = [0u32; BLOCK];
    for (b, block) in samples.chunks(BLOCK).enumerate() {
        let n = block.len();
        let (points, codes) = (&mut points[..n], &mut codes[..n]);
        let sweeps = sweeps.map(|s| &s[b * BLOCK..b * BLOCK + n]);
        transform_classify_serial(kernel, k, block, sweeps, points, codes);
        if cam.point_size == 1 {
            // One pixel a point: the projection of the whole block first, then the depth
            // test of the points that land.
            project_scalar(points, codes, cam, &mut pixels[..n], &mut bits[..n]);
            let mut landed = 0;
            for i in 0..n {
                // Without a branch: every point is written, and kept when it lands.
                (pixels[landed], bits[landed]) = (pixels[i], bits[i]);
                landed += usize::from(pixels[i] != u32::MAX);
            }
            scatter(&pixels[..landed], &bits[..landed], depth);
        } else {
            for (p, &c) in points.iter().zip(codes.iter()) {
                if c == 0 {
                    draw_point(p, cam, depth);
                }
            }
        }
    }
}

/// Each valid point's pixel (`u32::MAX`: it lands on none) and depth bits: what
/// [`draw_point`] computes for a point size of 1, the same operations in the same order.
#[inline(always)]
fn project_scalar(
    points: &[Point],
    codes: &[u8],
    cam: &CameraParams,
    pixels: &mut [u32],
    bits: &mut [u32],
) {
    let reach = (cam.width + cam.height + cam.point_size) as f32;
    for (((p, &c), pixel), b) in points.iter().zip(codes).zip(pixels).zip(bits) {
        let v = [p.x - cam.eye[0], p.y - cam.eye[1], p.z - cam.eye[2]];
        let z = dot(v, &cam.forward);
        let u = cam.cx + cam.focal * (dot(v, &cam.right) / z);
        let w = cam.cy + cam.focal * (dot(v, &cam.down) / z);
        let seen = (z > cam.near) & (z <= cam.far) & (u.abs() <= reach) & (w.abs() <= reach);
        let (col, row) = (u.floor() as i32, w.floor() as i32);
        let on = (col as u32) < cam.width && (row as u32) < cam.height;
        let landed = (c == 0) & seen & on;
        *pixel = if landed {
            row as u32 * cam.width + col as u32
        } else {
            u32::MAX
        };
        *b = z.to_bits();
    }
}

/// A depth image being drawn on the CPU.
pub struct CpuDepth {
    kernel: CpuKernel,
    cam: CameraParams,
    target: Target,
}

enum Target {
    /// One buffer per worker of the pool, each locked only by its worker.
    Private(Vec<Mutex<Vec<u32>>>),
    /// One buffer of atomics for all.
    Shared(Vec<AtomicU32>),
}

/// Samples per task for a call of `n` samples: a few tasks per worker, to balance the cores
/// (a stream hands over chunks of 256 Ki samples), in whole blocks.
fn task_len(n: usize) -> usize {
    let workers = rayon::current_num_threads().max(1);
    n.div_ceil(4 * workers).next_multiple_of(BLOCK).max(BLOCK)
}

impl CpuDepth {
    /// An empty image for `cam`, drawn with `kernel`.
    pub fn new(kernel: CpuKernel, cam: &CameraParams) -> CpuDepth {
        let pixels = cam.width as usize * cam.height as usize;
        let workers = rayon::current_num_threads().max(1);
        let target = if pixels * 4 * workers <= PRIVATE_LIMIT {
            // Each made by its worker at its first task: in parallel (the first touch of each
            // page, the kernel's page faults, is most of the cost), and not at all for a
            // worker that draws nothing.
            Target::Private((0..workers).map(|_| Mutex::new(Vec::new())).collect())
        } else {
            Target::Shared((0..pixels).map(|_| AtomicU32::new(EMPTY)).collect())
        };
        CpuDepth {
            kernel,
            cam: *cam,
            target,
        }
    }

    /// An empty image drawn into one shared buffer of atomics, as an image too large for a
    /// buffer per worker is, so that tests reach that path with small images.
    #[cfg(feature = "test-util")]
    #[doc(hidden)]
    pub fn new_shared(kernel: CpuKernel, cam: &CameraParams) -> CpuDepth {
        let pixels = cam.width as usize * cam.height as usize;
        CpuDepth {
            kernel,
            cam: *cam,
            target: Target::Shared((0..pixels).map(|_| AtomicU32::new(EMPTY)).collect()),
        }
    }

    /// Draws raw samples on all cores; invalid ones are skipped.
    pub fn draw(&mut self, k: &KernelParams, samples: &[Sample]) {
        self.draw_swept(k, samples, None)
    }

    /// [`CpuDepth::draw`] with each sample's sweep, for a rig whose servos have backlash.
    pub fn draw_swept(&mut self, k: &KernelParams, samples: &[Sample], sweeps: Option<&[Sweep]>) {
        let (kernel, cam) = (self.kernel, &self.cam);
        let pixels = cam.width as usize * cam.height as usize;
        if let Some(s) = sweeps {
            assert_eq!(s.len(), samples.len(), "one sweep per sample");
        }
        let task = task_len(samples.len());
        let part_sweeps = |i: usize, n: usize| sweeps.map(|s| &s[i * task..i * task + n]);
        match &self.target {
            Target::Private(buffers) => {
                samples.par_chunks(task).enumerate().for_each(|(i, part)| {
                    // The worker's own buffer: uncontended (a task runs on one worker).
                    let worker = rayon::current_thread_index().unwrap_or(0) % buffers.len();
                    let mut buf = buffers[worker].lock().unwrap_or_else(|e| e.into_inner());
                    if buf.is_empty() {
                        *buf = vec![EMPTY; pixels];
                    }
                    let sweeps = part_sweeps(i, part.len());
                    draw_serial(kernel, k, cam, part, sweeps, &mut buf[..])
                })
            }
            Target::Shared(depth) => {
                let depth = &depth[..];
                samples.par_chunks(task).enumerate().for_each(|(i, part)| {
                    let mut d = depth;
                    draw_serial(kernel, k, cam, part, part_sweeps(i, part.len()), &mut d)
                });
            }
        }
    }

    /// The depth buffer as f32 bits per pixel ([`EMPTY`] where nothing was drawn).
    pub fn finish(self) -> Vec<u32> {
        let mut buffers: Vec<Vec<u32>> = match self.target {
            Target::Private(buffers) => buffers
                .into_iter()
                .map(|b| b.into_inner().unwrap_or_else(|e| e.into_inner()))
                .filter(|b| !b.is_empty())
                .collect(),
            Target::Shared(depth) => vec![depth.into_iter().map(AtomicU32::into_inner).collect()],
        };
        if buffers.is_empty() {
            return vec![EMPTY; self.cam.width as usize * self.cam.height as usize];
        }
        let mut first = buffers.swap_remove(0);
        first
            .par_chunks_mut(1 << 16)
            .enumerate()
            .for_each(|(i, out)| {
                let (at, len) = (i << 16, out.len());
                for other in &buffers {
                    for (o, &b) in out.iter_mut().zip(&other[at..at + len]) {
                        *o = (*o).min(b);
                    }
                }
            });
        first
    }
}

/// The render of [`draw_serial`] eight samples at a time with AVX2 intrinsics: the
/// conversion's kernel ([`for_each_group`]) and validity test, then [`project_scalar`]'s
/// operations in the same order (no fused multiply-add), so the same pixels and depth bits.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{scatter, DepthMin, BLOCK};
    use crate::camera::CameraParams;
    use crate::cpu::transform::avx2::{for_each_group, reason_codes, Lanes};
    use crate::kernel::KernelParams;
    use crate::sample::{Sample, Sweep};

    /// For each mask of eight lanes, the lanes set in it, first: the permutation that packs
    /// the points that land to the front.
    static PACK: [[u32; 8]; 256] = {
        let mut table = [[0u32; 8]; 256];
        let mut mask = 0;
        while mask < 256 {
            let (mut lane, mut n) = (0, 0);
            while lane < 8 {
                if mask & (1 << lane) != 0 {
                    table[mask][n] = lane as u32;
                    n += 1;
                }
                lane += 1;
            }
            mask += 1;
        }
        table
    };

    /// The camera broadcast to eight lanes.
    struct Projection {
        eye: Lanes,
        forward: Lanes,
        right: Lanes,
        down: Lanes,
        cx: __m256,
        cy: __m256,
        focal: __m256,
        near: __m256,
        far: __m256,
        reach: __m256,
        width: __m256i,
        height: __m256i,
    }

    impl Projection {
        #[target_feature(enable = "avx2")]
        fn new(cam: &CameraParams) -> Projection {
            let s = _mm256_set1_ps;
            let row3 = |v: &[f32; 4]| (s(v[0]), s(v[1]), s(v[2]));
            Projection {
                eye: row3(&cam.eye),
                forward: row3(&cam.forward),
                right: row3(&cam.right),
                down: row3(&cam.down),
                cx: s(cam.cx),
                cy: s(cam.cy),
                focal: s(cam.focal),
                near: s(cam.near),
                far: s(cam.far),
                reach: s((cam.width + cam.height + cam.point_size) as f32),
                width: _mm256_set1_epi32(cam.width as i32),
                height: _mm256_set1_epi32(cam.height as i32),
            }
        }

        /// Eight points' pixels, depth bits, and which of them land (all bits set).
        #[target_feature(enable = "avx2")]
        #[inline]
        fn project(&self, (x, y, z): Lanes) -> (__m256i, __m256, __m256i) {
            let e = self.eye;
            let (vx, vy, vz) = (
                _mm256_sub_ps(x, e.0),
                _mm256_sub_ps(y, e.1),
                _mm256_sub_ps(z, e.2),
            );
            let dot = |(a, b, c): Lanes| {
                _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(vx, a), _mm256_mul_ps(vy, b)),
                    _mm256_mul_ps(vz, c),
                )
            };
            let depth = dot(self.forward);
            let u = _mm256_add_ps(
                self.cx,
                _mm256_mul_ps(self.focal, _mm256_div_ps(dot(self.right), depth)),
            );
            let w = _mm256_add_ps(
                self.cy,
                _mm256_mul_ps(self.focal, _mm256_div_ps(dot(self.down), depth)),
            );
            let abs = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
            let seen = _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(depth, self.near),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(depth, self.far),
                ),
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_and_ps(u, abs), self.reach),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_and_ps(w, abs), self.reach),
                ),
            );
            let col = _mm256_cvttps_epi32(_mm256_floor_ps(u));
            let row = _mm256_cvttps_epi32(_mm256_floor_ps(w));
            // 0 <= col < width, as unsigned compares: col > -1 and width > col.
            let none = _mm256_set1_epi32(-1);
            let on = _mm256_and_si256(
                _mm256_and_si256(
                    _mm256_cmpgt_epi32(col, none),
                    _mm256_cmpgt_epi32(self.width, col),
                ),
                _mm256_and_si256(
                    _mm256_cmpgt_epi32(row, none),
                    _mm256_cmpgt_epi32(self.height, row),
                ),
            );
            let pixel = _mm256_add_epi32(_mm256_mullo_epi32(row, self.width), col);
            (
                pixel,
                depth,
                _mm256_and_si256(_mm256_castps_si256(seen), on),
            )
        }
    }

    /// Draws the first `samples.len() / STEP * STEP` samples (whole groups of the kernel);
    /// returns how many.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn draw<D: DepthMin + ?Sized>(
        k: &KernelParams,
        cam: &CameraParams,
        samples: &[Sample],
        sweeps: Option<&[Sweep]>,
        depth: &mut D,
    ) -> usize {
        let proj = Projection::new(cam);
        // The points of a block that land, packed: eight lanes are stored each time.
        let mut pixels = [0u32; BLOCK + 8];
        let mut bits = [0u32; BLOCK + 8];
        let mut done = 0;
        for (b, block) in samples.chunks(BLOCK).enumerate() {
            let mut n = 0;
            let sweeps = sweeps.map(|s| &s[b * BLOCK..b * BLOCK + block.len()]);
            let grouped = for_each_group(k, block, sweeps, |_, raw, point| {
                let valid =
                    _mm256_cmpeq_epi32(reason_codes(&k.limits, raw), _mm256_setzero_si256());
                let (pixel, depth, seen) = proj.project(point);
                let landed = _mm256_and_si256(seen, valid);
                let mask = _mm256_movemask_ps(_mm256_castsi256_ps(landed)) as usize;
                // SAFETY: mask < 256; n <= BLOCK - 8 before a group (at most eight land per
                // group, BLOCK / 8 groups), so the eight lanes stored fit.
                unsafe {
                    let order = _mm256_loadu_si256(PACK[mask].as_ptr() as *const __m256i);
                    let pack = |v| _mm256_permutevar8x32_epi32(v, order);
                    _mm256_storeu_si256(pixels.as_mut_ptr().add(n) as *mut __m256i, pack(pixel));
                    _mm256_storeu_si256(
                        bits.as_mut_ptr().add(n) as *mut __m256i,
                        pack(_mm256_castps_si256(depth)),
                    );
                }
                n += mask.count_ones() as usize;
            });
            scatter(&pixels[..n], &bits[..n], depth);
            done += grouped;
            if grouped < block.len() {
                break;
            }
        }
        done
    }
}
