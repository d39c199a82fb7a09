//! The simulated camera: renders an 8-bit grey frame of the cell from ground truth spanning one
//! exposure.
//!
//! What a frame integrates, over the exposure `[t₀, t₁]`:
//! - the **room** behind the ball ([`Room`]): a tiled floor, walls cluttered with boards, posters
//!   and bars, a ceiling, painted procedurally from the scene's seed and fixed to the world, so
//!   it moves in the image exactly as the camera does;
//! - the **ball**: the true sphere (its silhouette is an ellipse off the optical axis), Lambert
//!   shaded with ambient light, its edge anti-aliased by the exact area each pixel has inside it;
//! - **motion blur** of both: the ball is rendered at sub-instants of the exposure (as many as its
//!   image moves by quarter pixels), each interpolated between truth samples; the background is
//!   ray cast at mid-exposure and smeared along each pixel's own flow between the camera's poses
//!   at `t₀` and `t₁` (a point seen at pixel x moves along `f(τ)`, so `I_τ(x) ≈ I_mid(x − f(τ))`);
//! - **light**: the scene's illumination scales everything; shadow bands across the path
//!   (slabs of world x) take away the fraction `shadow_depth` of the direct light, on the floor
//!   and walls and on the ball as it crosses them;
//! - **sensor noise**: Gaussian of the sample's `sensor_noise_sd_dn`, reproducible per frame
//!   sequence, then rounding to 8 bits with clipping.
//!
//! [`Renderer::render`] never allocates; a still camera's background is reused from frame to
//! frame (it would render to the same values). The per-pixel loops also have an AVX2 build,
//! taken where the CPU has it, that renders the same bytes.

mod ball;
mod motion;
mod noise;
mod room;
mod scene;

pub use scene::{BallTruth, Light, Room, Scene, SceneSample, ShadowBand, TruthError};

use nalgebra::Isometry3;
use shared_types::camera::CameraIntrinsics;

use ball::{BallView, Bounds};
use noise::NoiseTable;
use room::PaintedRoom;

/// Which frame to render.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRequest {
    /// Frame sequence number (selects the frame's noise).
    pub sequence: u64,
    /// Start of the exposure (ns, the samples' clock).
    pub exposure_start_nanos: u64,
    /// End of the exposure (ns).
    pub exposure_end_nanos: u64,
}

/// The scene could not be set up for rendering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RendererCreateError {
    /// A scene parameter is out of range.
    #[error("scene: `{field}` {problem}")]
    Scene {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// The camera is unusable.
    #[error("camera: {problem}")]
    Camera {
        /// What is wrong with it.
        problem: String,
    },
}

/// A frame could not be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// The exposure ends before it starts, or lasts no time.
    #[error("exposure [{start_nanos}, {end_nanos}] ns is empty")]
    EmptyExposure {
        /// Start (ns).
        start_nanos: u64,
        /// End (ns).
        end_nanos: u64,
    },
    /// The samples do not span the exposure.
    #[error(
        "truth samples span [{first_nanos}, {last_nanos}] ns, the exposure [{start_nanos}, {end_nanos}] ns is not inside"
    )]
    NotCovered {
        /// Stamp of the first sample (0 without samples).
        first_nanos: u64,
        /// Stamp of the last sample (0 without samples).
        last_nanos: u64,
        /// Exposure start (ns).
        start_nanos: u64,
        /// Exposure end (ns).
        end_nanos: u64,
    },
    /// The samples are not in time order.
    #[error("truth sample {index} (stamp {stamp_nanos} ns) is earlier than the one before")]
    OutOfOrder {
        /// Index of the offending sample.
        index: usize,
        /// Its stamp.
        stamp_nanos: u64,
    },
    /// A sample holds a value that is not finite or out of range.
    #[error("truth sample {index}: {problem}")]
    InvalidSample {
        /// Index of the offending sample.
        index: usize,
        /// What is wrong.
        problem: &'static str,
    },
    /// The pixel buffer cannot hold the image.
    #[error(
        "a {width}×{height} image with stride {stride} needs {needed} B, the buffer has {len} B"
    )]
    Buffer {
        /// Image width (px).
        width: usize,
        /// Image height (px).
        height: usize,
        /// Row stride (B).
        stride: usize,
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        len: usize,
    },
}

/// What the background buffers were last rendered for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct BackgroundKey {
    start: Isometry3<f64>,
    mid: Isometry3<f64>,
    end: Isometry3<f64>,
    illumination: f64,
    shadow_depth: f64,
}

/// Sub-instants at which the ball is rendered, at most; the ball's image moves at most a
/// quarter pixel between two of them until this cap.
const MAX_BALL_INSTANTS: usize = 64;
/// Pixel-instants the ball may cost per frame: a ball filling much of the image is rendered at
/// fewer instants rather than late.
const BALL_PIXEL_BUDGET: usize = 1_200_000;
/// Spacing of the rays cast through the image (px); between them exit points are interpolated.
const CAST_STEP: usize = 4;
/// Side of the square tiles over which the background blur takes one flow (px).
const BLUR_TILE: usize = 32;
/// A block whose corner rays leave through different faces.
const MIXED_FACES: usize = usize::MAX;
/// Taps of the background blur per pixel, at most (0.5 px apart until this cap).
const MAX_BLUR_TAPS: usize = 32;

/// Renders frames of one scene seen by one camera; holds every buffer a frame needs.
#[derive(Debug, Clone)]
pub struct Renderer {
    camera: CameraIntrinsics,
    scene: Scene,
    room: PaintedRoom,
    noise: NoiseTable,
    background_mid: Vec<f32>,
    background_blurred: Vec<f32>,
    /// Faces and exit points of the rays of every `CAST_STEP`-th pixel, both ways.
    cast_grid: Vec<(usize, [f32; 3])>,
    /// The exit points interpolated to one pixel row at every grid column, per world axis.
    edge_points: [Vec<f32>; 3],
    /// The face all four corners of each block of a block row see, `MIXED_FACES` if they differ.
    block_faces: Vec<usize>,
    /// The point each pixel of a row sees, per world axis.
    row_points: [Vec<f32>; 3],
    coverage: Vec<f32>,
    radiance: Vec<f32>,
    noise_row: Vec<f32>,
    background_key: Option<(BackgroundKey, bool)>,
    ball_bounds: Bounds,
    /// Whether the CPU runs AVX2: the hot loops then take their AVX2 build, which gives the same
    /// bits (Rust never fuses a multiply and an add on its own).
    avx2: bool,
    /// Whether the CPU runs AVX-512 (F, VL, DQ): the ball's loop, long in `f64` square roots
    /// and divisions, then takes eight pixels an instruction, again to the same bits.
    avx512: bool,
}

impl Renderer {
    /// Paints the scene and allocates every buffer (the only allocation of the renderer).
    pub fn new(camera: CameraIntrinsics, scene: Scene) -> Result<Self, RendererCreateError> {
        let bad = |field, problem: String| RendererCreateError::Scene { field, problem };
        let r = &scene.room;
        if !(r.max_x_m > r.min_x_m && r.half_width_m > 0.0 && r.height_m > 0.0) {
            return Err(bad("room", format!("is not a box: {r:?}")));
        }
        if !(scene.texel_m >= 1e-3 && scene.texel_m <= 1.0) {
            return Err(bad(
                "texel_m",
                format!("must lie in [0.001, 1] m, got {}", scene.texel_m),
            ));
        }
        let l = &scene.light;
        if !(l.towards_light_in_world.norm() > 0.0 && l.towards_light_in_world.norm().is_finite()) {
            return Err(bad(
                "light.towards_light_in_world",
                "must be a non-zero vector".into(),
            ));
        }
        for (field, value) in [
            ("light.ambient", l.ambient),
            ("light.direct", l.direct),
            ("ball_albedo", scene.ball_albedo),
            ("texture_contrast", scene.texture_contrast),
            ("shadow_softness_m", scene.shadow_softness_m),
            ("full_scale_dn", scene.full_scale_dn),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(bad(field, format!("must be finite and ≥ 0, got {value}")));
            }
        }
        if camera.width_px < 2
            || camera.height_px < 2
            || !(camera.focal_x_px > 0.0 && camera.focal_y_px > 0.0)
        {
            return Err(RendererCreateError::Camera {
                problem: format!(
                    "{}×{} px with focal lengths {} and {} px",
                    camera.width_px, camera.height_px, camera.focal_x_px, camera.focal_y_px
                ),
            });
        }
        let pixels = camera.frame_bytes();
        Ok(Self {
            camera,
            room: PaintedRoom::paint(&scene),
            noise: NoiseTable::new(scene.seed),
            scene,
            background_mid: vec![0.0; pixels],
            background_blurred: vec![0.0; pixels],
            cast_grid: vec![
                (0, [0.0; 3]);
                ((camera.width_px as usize).div_ceil(CAST_STEP) + 1)
                    * ((camera.height_px as usize).div_ceil(CAST_STEP) + 1)
            ],
            edge_points: core::array::from_fn(|_| {
                vec![0.0; (camera.width_px as usize).div_ceil(CAST_STEP) + 1]
            }),
            block_faces: vec![0; (camera.width_px as usize).div_ceil(CAST_STEP)],
            row_points: core::array::from_fn(|_| {
                vec![0.0; (camera.width_px as usize).div_ceil(CAST_STEP) * CAST_STEP]
            }),
            coverage: vec![0.0; pixels],
            radiance: vec![0.0; pixels],
            noise_row: vec![0.0; camera.width_px as usize + 4],
            background_key: None,
            ball_bounds: Bounds::default(),
            avx2: cpu_has_avx2(),
            avx512: cpu_has_avx512(),
        })
    }

    /// The camera.
    pub fn camera(&self) -> &CameraIntrinsics {
        &self.camera
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Renders `frame` from `samples` (in time order, the first at or before the exposure's
    /// start, the last at or after its end) into `pixels`, rows `stride` bytes apart.
    ///
    /// The illumination, shadow depth and noise level are those of the first sample at or after
    /// mid-exposure (they change only between throws).
    pub fn render(
        &mut self,
        frame: &FrameRequest,
        samples: &[SceneSample],
        stride: usize,
        pixels: &mut [u8],
    ) -> Result<(), RenderError> {
        self.validate(frame, samples, stride, pixels.len())?;
        let (start, end) = (frame.exposure_start_nanos, frame.exposure_end_nanos);
        let mid_nanos = 0.5 * (start as f64 + end as f64);
        let lighting = &samples[samples
            .partition_point(|s| (s.stamp_nanos as f64) < mid_nanos)
            .min(samples.len() - 1)];
        let (illumination, shadow_depth) = (lighting.illumination, lighting.shadow_depth);

        let key = BackgroundKey {
            start: motion::at(samples, start as f64).world_from_camera,
            mid: motion::at(samples, mid_nanos).world_from_camera,
            end: motion::at(samples, end as f64).world_from_camera,
            illumination,
            shadow_depth,
        };
        let blurred = match self.background_key {
            Some((cached, blurred)) if cached == key => blurred,
            _ => {
                self.cast_background(&key);
                let blurred = motion::moved(&key.start, &key.end);
                if blurred {
                    self.blur_background(&key);
                }
                self.background_key = Some((key, blurred));
                blurred
            }
        };

        self.render_ball(samples, start, end, illumination, shadow_depth);

        let sd = lighting.sensor_noise_sd_dn.max(0.0) as f32;
        self.compose(frame.sequence, blurred, sd, stride, pixels);
        Ok(())
    }

    /// Writes the frame: background, ball and noise of every pixel, rounded to 8 bits.
    fn compose(&mut self, sequence: u64, blurred: bool, sd: f32, stride: usize, pixels: &mut [u8]) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU was found to support AVX2.
            unsafe { self.compose_avx2(sequence, blurred, sd, stride, pixels) };
            return;
        }
        self.compose_portable(sequence, blurred, sd, stride, pixels);
    }

    /// [`Renderer::compose`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn compose_avx2(
        &mut self,
        sequence: u64,
        blurred: bool,
        sd: f32,
        stride: usize,
        pixels: &mut [u8],
    ) {
        self.compose_portable(sequence, blurred, sd, stride, pixels);
    }

    #[inline(always)]
    fn compose_portable(
        &mut self,
        sequence: u64,
        blurred: bool,
        sd: f32,
        stride: usize,
        pixels: &mut [u8],
    ) {
        let (width, height) = (
            self.camera.width_px as usize,
            self.camera.height_px as usize,
        );
        let background = if blurred {
            &self.background_blurred
        } else {
            &self.background_mid
        };
        let frame_noise = self.noise.frame(sequence);
        let blocks_per_row = width.div_ceil(4);
        let b = self.ball_bounds;
        for y in 0..height {
            let row = y * width;
            let out = &mut pixels[y * stride..y * stride + width];
            if sd > 0.0 {
                for (k, chunk) in self
                    .noise_row
                    .chunks_exact_mut(4)
                    .take(blocks_per_row)
                    .enumerate()
                {
                    chunk.copy_from_slice(&frame_noise.block((y * blocks_per_row + k) as u64));
                }
            }
            // The ball's columns on this row; outside them only background and noise.
            let (ball_x0, ball_x1) = if y >= b.y0 && y < b.y1 {
                (b.x0.min(width), b.x1.clamp(b.x0.min(width), width))
            } else {
                (width, width)
            };
            let background = &background[row..row + width];
            let noise = &self.noise_row[..width];
            quantise_run(
                &mut out[..ball_x0],
                &background[..ball_x0],
                &noise[..ball_x0],
                sd,
            );
            for x in ball_x0..ball_x1 {
                let i = row + x;
                let mut value =
                    background[x] * (1.0 - self.coverage[i].min(1.0)) + self.radiance[i];
                if sd > 0.0 {
                    value += sd * noise[x];
                }
                out[x] = quantise(value);
            }
            quantise_run(
                &mut out[ball_x1..],
                &background[ball_x1..],
                &noise[ball_x1..],
                sd,
            );
        }
    }

    /// Checks what [`Renderer::render`] checks, without rendering: whether `samples` span the
    /// exposure, in order and finite, and whether `pixels_len` bytes with rows `stride` apart
    /// hold the image.
    pub fn validate(
        &self,
        frame: &FrameRequest,
        samples: &[SceneSample],
        stride: usize,
        pixels_len: usize,
    ) -> Result<(), RenderError> {
        let (width, height) = (
            self.camera.width_px as usize,
            self.camera.height_px as usize,
        );
        let needed = stride * (height - 1) + width;
        if stride < width || pixels_len < needed {
            return Err(RenderError::Buffer {
                width,
                height,
                stride,
                needed,
                len: pixels_len,
            });
        }
        let (start, end) = (frame.exposure_start_nanos, frame.exposure_end_nanos);
        if end <= start {
            return Err(RenderError::EmptyExposure {
                start_nanos: start,
                end_nanos: end,
            });
        }
        check_samples(samples, start, end)
    }

    /// Ray casts the room at mid-exposure: the radiance (DN) of every pixel.
    ///
    /// Rays are cast every `CAST_STEP` pixels both ways; inside a block whose four corner rays
    /// leave through the same face (a face is convex, so the whole block sees only it) the exit
    /// point is interpolated bilinearly — the plane's projective map is nearly affine over a few
    /// pixels — and only the texture is read per pixel. Blocks across a crease are cast per pixel.
    fn cast_background(&mut self, key: &BackgroundKey) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU was found to support AVX2.
            unsafe { self.cast_background_avx2(key) };
            return;
        }
        self.cast_background_portable(key);
    }

    /// [`Renderer::cast_background`] compiled for AVX2: eight pixels per instruction.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn cast_background_avx2(&mut self, key: &BackgroundKey) {
        self.cast_background_portable(key);
    }

    #[inline(always)]
    fn cast_background_portable(&mut self, key: &BackgroundKey) {
        let Self {
            camera,
            room,
            background_mid,
            cast_grid,
            edge_points,
            block_faces,
            row_points,
            scene,
            ..
        } = self;
        let (width, height) = (camera.width_px as usize, camera.height_px as usize);
        let origin = key.mid.translation.vector.map(|v| v as f32);
        let origin = [origin.x, origin.y, origin.z];
        let gain = (illumination_gain(key.illumination) * scene.full_scale_dn) as f32;
        let depth = key.shadow_depth.clamp(0.0, 1.0) as f32;
        let grid_width = width.div_ceil(CAST_STEP) + 1;
        let grid_height = height.div_ceil(CAST_STEP) + 1;
        for j in 0..grid_height {
            for i in 0..grid_width {
                let ray = camera_ray(
                    camera,
                    &key.mid,
                    (i * CAST_STEP) as f64,
                    (j * CAST_STEP) as f64,
                );
                cast_grid[j * grid_width + i] = room.exit(origin, ray);
            }
        }
        let inv_step = 1.0 / CAST_STEP as f32;
        let blocks = grid_width - 1;
        for y in 0..height {
            let bj = y / CAST_STEP;
            let (top, bottom) = (
                &cast_grid[bj * grid_width..(bj + 1) * grid_width],
                &cast_grid[(bj + 1) * grid_width..(bj + 2) * grid_width],
            );
            if y % CAST_STEP == 0 {
                for (bi, face) in block_faces.iter_mut().enumerate() {
                    let first = top[bi].0;
                    let one_face = [top[bi + 1].0, bottom[bi].0, bottom[bi + 1].0]
                        .iter()
                        .all(|&f| f == first);
                    *face = if one_face { first } else { MIXED_FACES };
                }
            }
            // The exit point at the row, down each grid column, then across each block; every
            // axis in a loop of its own (wide instructions).
            let wy = (y - bj * CAST_STEP) as f32 * inv_step;
            for (axis, (edge, points)) in edge_points
                .iter_mut()
                .zip(row_points.iter_mut())
                .enumerate()
            {
                for ((e, a), b) in edge.iter_mut().zip(top).zip(bottom) {
                    *e = a.1[axis] + wy * (b.1[axis] - a.1[axis]);
                }
                for (bi, block) in points.chunks_exact_mut(CAST_STEP).take(blocks).enumerate() {
                    let (left, right) = (edge[bi], edge[bi + 1]);
                    for (k, p) in block.iter_mut().enumerate() {
                        *p = left + (k as f32 * inv_step) * (right - left);
                    }
                }
            }
            // Runs of blocks on one face are shaded in one pass; blocks across a crease per pixel.
            let out = &mut background_mid[y * width..(y + 1) * width];
            let mut bi = 0;
            while bi < blocks {
                let face = block_faces[bi];
                let run_end = block_faces[bi..]
                    .iter()
                    .position(|&f| f != face)
                    .map_or(blocks, |n| bi + n);
                let pixels = bi * CAST_STEP..(run_end * CAST_STEP).min(width);
                if face == MIXED_FACES {
                    for x in pixels {
                        let ray = camera_ray(camera, &key.mid, x as f64, y as f64);
                        let hit = room.cast(origin, ray);
                        out[x] = gain * (hit.radiance + depth * hit.shadowed);
                    }
                } else {
                    let (au, av) = room.face_axes(face);
                    room.shade_row(
                        face,
                        &row_points[au][pixels.clone()],
                        &row_points[av][pixels.clone()],
                        &row_points[0][pixels.clone()],
                        gain,
                        depth,
                        &mut out[pixels],
                    );
                }
                bi = run_end;
            }
        }
    }

    /// Smears the mid-exposure background along the flow over the exposure.
    ///
    /// The flow of a moving camera is smooth across the image (rotation moves every point alike,
    /// translation by the inverse of its depth), so it is taken per tile of 32×32 px, at the
    /// tile's centre, and each tile is the mean of shifted copies of the mid-exposure image,
    /// 0.5 px apart along the flow. Near a crease between floor and wall, where depth jumps,
    /// a tile's flow can differ from its pixels' by a fraction of the blur length.
    fn blur_background(&mut self, key: &BackgroundKey) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU was found to support AVX2.
            unsafe { self.blur_background_avx2(key) };
            return;
        }
        self.blur_background_portable(key);
    }

    /// [`Renderer::blur_background`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn blur_background_avx2(&mut self, key: &BackgroundKey) {
        self.blur_background_portable(key);
    }

    #[inline(always)]
    fn blur_background_portable(&mut self, key: &BackgroundKey) {
        let Self {
            camera,
            room,
            background_mid: source,
            background_blurred,
            avx2,
            ..
        } = self;
        let avx2 = *avx2;
        let (width, height) = (camera.width_px as usize, camera.height_px as usize);
        let project = |pose: &Isometry3<f64>, p: &[f32; 3]| {
            let q = pose.inverse_transform_point(&nalgebra::Point3::new(
                f64::from(p[0]),
                f64::from(p[1]),
                f64::from(p[2]),
            ));
            let z = q.z.max(1e-4);
            (
                camera.principal_x_px + camera.focal_x_px * q.x / z,
                camera.principal_y_px + camera.focal_y_px * q.y / z,
            )
        };
        let origin = key.mid.translation.vector.map(|v| v as f32);
        let origin = [origin.x, origin.y, origin.z];
        for ty in (0..height).step_by(BLUR_TILE) {
            let y_end = (ty + BLUR_TILE).min(height);
            for tx in (0..width).step_by(BLUR_TILE) {
                let x_end = (tx + BLUR_TILE).min(width);
                let (px, py) = ((tx + x_end) / 2, (ty + y_end) / 2);
                let ray = camera_ray(camera, &key.mid, px as f64, py as f64);
                let (_, hit) = room.exit(origin, ray);
                let (x0, y0) = project(&key.start, &hit);
                let (x1, y1) = project(&key.end, &hit);
                let (f0x, f0y) = (x0 - px as f64, y0 - py as f64);
                let (dx, dy) = (x1 - x0, y1 - y0);
                let length = (dx * dx + dy * dy).sqrt();
                let taps = ((length / 0.5).ceil() as usize + 1).min(MAX_BLUR_TAPS);
                let weight = 1.0 / taps as f32;
                // I_τ(x) ≈ I_mid(x − f(τ)): each tap reads the mid image back along the flow.
                let mut shifts = [(ColumnShift { first: 0, wx: 0.0 }, 0.0); MAX_BLUR_TAPS];
                for (k, tap) in shifts[..taps].iter_mut().enumerate() {
                    let tau = (k as f64 + 0.5) / taps as f64;
                    let (sx, sy) = (-(f0x + tau * dx), -(f0y + tau * dy));
                    *tap = (ColumnShift::new(tx, sx), sy);
                }
                // A tile row sums all its taps in a local buffer, stored once.
                for y in ty..y_end {
                    let mut sum = [0.0f32; BLUR_TILE];
                    let sum = &mut sum[..x_end - tx];
                    for &(shift, sy) in &shifts[..taps] {
                        let fy = (y as f64 + sy).clamp(0.0, (height - 1) as f64);
                        let iy = fy as usize; // fy ≥ 0: truncation is the floor
                        let wy = (fy - iy as f64) as f32;
                        let iy1 = (iy + 1).min(height - 1);
                        accumulate_shifted_row(
                            sum,
                            &source[iy * width..(iy + 1) * width],
                            &source[iy1 * width..(iy1 + 1) * width],
                            shift,
                            wy,
                            weight,
                            avx2,
                        );
                    }
                    background_blurred[y * width + tx..y * width + x_end].copy_from_slice(sum);
                }
            }
        }
    }

    /// Accumulates the ball over the exposure into the coverage and radiance buffers, in the
    /// AVX-512 or AVX2 build where the CPU runs it (the ball's loop is long in `f64` square
    /// roots and divisions).
    fn render_ball(
        &mut self,
        samples: &[SceneSample],
        start: u64,
        end: u64,
        illumination: f64,
        shadow_depth: f64,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx512 {
                // SAFETY: `avx512` is set only where the CPU was found to support its features.
                unsafe { self.render_ball_avx512(samples, start, end, illumination, shadow_depth) };
                return;
            }
            if self.avx2 {
                // SAFETY: `avx2` is set only where the CPU was found to support AVX2.
                unsafe { self.render_ball_avx2(samples, start, end, illumination, shadow_depth) };
                return;
            }
        }
        self.render_ball_portable(samples, start, end, illumination, shadow_depth);
    }

    /// [`Renderer::render_ball`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn render_ball_avx2(
        &mut self,
        samples: &[SceneSample],
        start: u64,
        end: u64,
        illumination: f64,
        shadow_depth: f64,
    ) {
        self.render_ball_portable(samples, start, end, illumination, shadow_depth);
    }

    /// [`Renderer::render_ball`] compiled for AVX-512.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512vl,avx512dq")]
    fn render_ball_avx512(
        &mut self,
        samples: &[SceneSample],
        start: u64,
        end: u64,
        illumination: f64,
        shadow_depth: f64,
    ) {
        self.render_ball_portable(samples, start, end, illumination, shadow_depth);
    }

    #[inline(always)]
    fn render_ball_portable(
        &mut self,
        samples: &[SceneSample],
        start: u64,
        end: u64,
        illumination: f64,
        shadow_depth: f64,
    ) {
        let width = self.camera.width_px as usize;
        let previous = self.ball_bounds;
        for y in previous.y0..previous.y1 {
            let row = y * width;
            self.coverage[row + previous.x0..row + previous.x1].fill(0.0);
            self.radiance[row + previous.x0..row + previous.x1].fill(0.0);
        }
        self.ball_bounds = Bounds::default();
        let duration = (end - start) as f64;
        let view_at = |time: f64| {
            let instant = motion::at(samples, time);
            instant.ball.map(|ball| {
                ball_view(
                    &self.scene,
                    &self.room,
                    &ball,
                    &instant.world_from_camera,
                    illumination,
                    shadow_depth,
                )
            })
        };
        let (first, last) = (view_at(start as f64), view_at(end as f64));
        // Enough instants that the ball's image moves by at most a quarter pixel between two.
        let travel_px = match (first, last) {
            (Some(a), Some(b)) => {
                let p = |v: &BallView| {
                    let z = v.centre_in_camera.z.max(1e-3);
                    (
                        self.camera.focal_x_px * v.centre_in_camera.x / z,
                        self.camera.focal_y_px * v.centre_in_camera.y / z,
                        self.camera.focal_x_px * v.radius_m / z,
                    )
                };
                let ((ax, ay, ar), (bx, by, br)) = (p(&a), p(&b));
                ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt() + (br - ar).abs()
            }
            // The ball enters or leaves the scene during the exposure.
            _ => 16.0,
        };
        let area = [first, last]
            .iter()
            .flatten()
            .map(|v| v.bounds(&self.camera).area())
            .max()
            .unwrap_or(0)
            .max(1);
        let instants = ((travel_px / 0.25).ceil() as usize + 1)
            .min(MAX_BALL_INSTANTS)
            .min((BALL_PIXEL_BUDGET / area).max(1));
        let weight = 1.0 / instants as f64;
        for k in 0..instants {
            let time = start as f64 + (k as f64 + 0.5) / instants as f64 * duration;
            let Some(view) = view_at(time) else { continue };
            let bounds = view.bounds(&self.camera);
            if bounds.is_empty() {
                continue;
            }
            view.accumulate(
                &self.camera,
                bounds,
                weight,
                &mut self.coverage,
                &mut self.radiance,
            );
            self.ball_bounds = self.ball_bounds.union(&bounds);
        }
    }
}

/// The world direction of the ray through pixel `(x, y)` of `camera` seen from `pose`:
/// `R·(X, Y, 1)`.
fn camera_ray(camera: &CameraIntrinsics, pose: &Isometry3<f64>, x: f64, y: f64) -> [f32; 3] {
    let d = pose.rotation
        * nalgebra::Vector3::new(
            (x - camera.principal_x_px) / camera.focal_x_px,
            (y - camera.principal_y_px) / camera.focal_y_px,
            1.0,
        );
    [d.x as f32, d.y as f32, d.z as f32]
}

/// The ball as the camera sees it, lit: the shadow bands dim its direct light by where its
/// centre is.
fn ball_view(
    scene: &Scene,
    room: &PaintedRoom,
    ball: &BallTruth,
    world_from_camera: &Isometry3<f64>,
    illumination: f64,
    shadow_depth: f64,
) -> BallView {
    let light = &scene.light;
    let gain = illumination_gain(illumination) * scene.full_scale_dn * scene.ball_albedo;
    let band = f64::from(room.band(ball.centre_in_world.x as f32));
    let direct = light.direct * (1.0 - shadow_depth.clamp(0.0, 1.0) * band);
    BallView {
        centre_in_camera: world_from_camera.inverse_transform_vector(
            &(ball.centre_in_world - world_from_camera.translation.vector),
        ),
        radius_m: ball.radius_m,
        towards_light_in_camera: world_from_camera
            .inverse_transform_vector(&light.towards_light_in_world.normalize()),
        lit_dn: gain * (light.ambient + direct),
        ambient_dn: gain * light.ambient,
    }
}

/// The horizontal part of a blur tap over a tile, the same for all its rows (so computed once):
/// the tile's columns `x_start + j` read the mid image at `x_start + j + shift_x`.
#[derive(Debug, Clone, Copy)]
struct ColumnShift {
    /// Column of the left neighbour of the tile's first pixel's sample.
    first: isize,
    /// Weight of the right neighbour.
    wx: f32,
}

impl ColumnShift {
    fn new(x_start: usize, shift_x: f64) -> Self {
        let shift_floor = shift_x.floor();
        Self {
            first: x_start as isize + shift_floor as isize,
            wx: (shift_x - shift_floor) as f32,
        }
    }
}

/// Adds `weight` times the bilinear sample of rows `row0`/`row1` (vertical weight `wy` on
/// `row1`) at the columns of `shift` to `out[j]`, clamping at the image's sides.
/// With `avx2` (the CPU supports it), whole tile rows take explicit AVX2 loads: the compiler
/// would make the reads one column over from shuffles of the aligned ones.
#[inline(always)]
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
fn accumulate_shifted_row(
    out: &mut [f32],
    row0: &[f32],
    row1: &[f32],
    shift: ColumnShift,
    wy: f32,
    weight: f32,
    avx2: bool,
) {
    let width = row0.len() as isize;
    let ColumnShift { first, wx } = shift;
    let (w00, w01) = ((1.0 - wx) * (1.0 - wy) * weight, wx * (1.0 - wy) * weight);
    let (w10, w11) = ((1.0 - wx) * wy * weight, wx * wy * weight);
    // Columns whose two neighbours both lie in the image, for the straight (vectorised) loop.
    let lo = (-first).clamp(0, out.len() as isize) as usize;
    let hi = (width - 1 - first).clamp(lo as isize, out.len() as isize) as usize;
    // A whole tile row inside the image, the common case: fixed lengths, so the loop is
    // unrolled into a few wide instructions with no bounds checks.
    if lo == 0 && hi == out.len() {
        let s = first as usize;
        if let (Ok(out), Some(a), Some(c)) = (
            <&mut [f32; BLUR_TILE]>::try_from(&mut *out),
            row0[s..].first_chunk::<{ BLUR_TILE + 1 }>(),
            row1[s..].first_chunk::<{ BLUR_TILE + 1 }>(),
        ) {
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the caller found that the CPU supports AVX2.
                unsafe { accumulate_tile_row_avx2(out, a, c, [w00, w01, w10, w11]) };
                return;
            }
            for j in 0..BLUR_TILE {
                out[j] += w00 * a[j] + w01 * a[j + 1] + w10 * c[j] + w11 * c[j + 1];
            }
            return;
        }
    }
    if hi > lo {
        let s = (first + lo as isize) as usize;
        let n = hi - lo;
        for ((((o, a), b), c), d) in out[lo..hi]
            .iter_mut()
            .zip(&row0[s..s + n])
            .zip(&row0[s + 1..s + 1 + n])
            .zip(&row1[s..s + n])
            .zip(&row1[s + 1..s + 1 + n])
        {
            *o += w00 * a + w01 * b + w10 * c + w11 * d;
        }
    }
    let clamped = |x: isize| x.clamp(0, width - 1) as usize;
    for j in (0..lo).chain(hi..out.len()) {
        let x = first + j as isize;
        let (a, b) = (clamped(x), clamped(x + 1));
        out[j] += w00 * row0[a] + w01 * row0[b] + w10 * row1[a] + w11 * row1[b];
    }
}

/// Whether the CPU runs AVX-512 F, VL and DQ.
fn cpu_has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512dq")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the CPU runs AVX2.
fn cpu_has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `out[j] += w[0]·a[j] + w[1]·a[j + 1] + w[2]·c[j] + w[3]·c[j + 1]` over a tile row, eight
/// columns per instruction, each operation rounded as in the scalar loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn accumulate_tile_row_avx2(
    out: &mut [f32; BLUR_TILE],
    a: &[f32; BLUR_TILE + 1],
    c: &[f32; BLUR_TILE + 1],
    w: [f32; 4],
) {
    use std::arch::x86_64::*;
    let (w00, w01) = (_mm256_set1_ps(w[0]), _mm256_set1_ps(w[1]));
    let (w10, w11) = (_mm256_set1_ps(w[2]), _mm256_set1_ps(w[3]));
    for k in (0..BLUR_TILE).step_by(8) {
        // SAFETY: lanes k..k + 8 of `out` and k..k + 9 of `a` and `c` lie in the arrays.
        unsafe {
            let o = out.as_mut_ptr().add(k);
            let (a, c) = (a.as_ptr().add(k), c.as_ptr().add(k));
            let sum = _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_add_ps(
                        _mm256_mul_ps(w00, _mm256_loadu_ps(a)),
                        _mm256_mul_ps(w01, _mm256_loadu_ps(a.add(1))),
                    ),
                    _mm256_mul_ps(w10, _mm256_loadu_ps(c)),
                ),
                _mm256_mul_ps(w11, _mm256_loadu_ps(c.add(1))),
            );
            _mm256_storeu_ps(o, _mm256_add_ps(_mm256_loadu_ps(o), sum));
        }
    }
}

/// A radiance (DN) rounded to 8 bits, clipped to [0, 255].
#[inline]
fn quantise(value: f32) -> u8 {
    (value.clamp(0.0, 255.0) + 0.5) as u8
}

/// `out[x] = quantise(background[x] + sd·noise[x])` over a run of pixels without the ball, in a
/// loop free of branches so that it vectorises.
fn quantise_run(out: &mut [u8], background: &[f32], noise: &[f32], sd: f32) {
    if sd > 0.0 {
        for ((o, &v), &n) in out.iter_mut().zip(background).zip(noise) {
            *o = quantise(v + sd * n);
        }
    } else {
        for (o, &v) in out.iter_mut().zip(background) {
            *o = quantise(v);
        }
    }
}

/// The illumination as a gain: non-finite or negative values give darkness.
fn illumination_gain(illumination: f64) -> f64 {
    if illumination.is_finite() {
        illumination.max(0.0)
    } else {
        0.0
    }
}

fn check_samples(samples: &[SceneSample], start: u64, end: u64) -> Result<(), RenderError> {
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return Err(RenderError::NotCovered {
            first_nanos: 0,
            last_nanos: 0,
            start_nanos: start,
            end_nanos: end,
        });
    };
    if first.stamp_nanos > start || last.stamp_nanos < end || samples.len() < 2 {
        return Err(RenderError::NotCovered {
            first_nanos: first.stamp_nanos,
            last_nanos: last.stamp_nanos,
            start_nanos: start,
            end_nanos: end,
        });
    }
    for (index, pair) in samples.windows(2).enumerate() {
        if pair[1].stamp_nanos < pair[0].stamp_nanos {
            return Err(RenderError::OutOfOrder {
                index: index + 1,
                stamp_nanos: pair[1].stamp_nanos,
            });
        }
    }
    for (index, sample) in samples.iter().enumerate() {
        let invalid = |problem| Err(RenderError::InvalidSample { index, problem });
        let pose = &sample.world_from_camera;
        if !pose.translation.vector.iter().all(|v| v.is_finite())
            || !pose.rotation.coords.iter().all(|v| v.is_finite())
        {
            return invalid("camera pose is not finite");
        }
        if let Some(ball) = &sample.ball {
            if !(ball.centre_in_world.iter().all(|v| v.is_finite())
                && ball.velocity_in_world.iter().all(|v| v.is_finite()))
            {
                return invalid("ball position or velocity is not finite");
            }
            if !(ball.radius_m.is_finite() && ball.radius_m > 0.0) {
                return invalid("ball radius is not positive");
            }
        }
        if !sample.sensor_noise_sd_dn.is_finite() {
            return invalid("sensor noise is not finite");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// A camera looking down 0.2 rad, turning and sliding over the exposure; a ball about
    /// `ball_distance_m` ahead near the optical axis crossing the view.
    fn moving_samples(ball_distance_m: f64) -> Vec<SceneSample> {
        let looking_along_x = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        (0..=12)
            .map(|k| {
                let t = k as f64 * 0.25e-3;
                let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2.0 * t);
                let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.2 + 0.5 * t);
                SceneSample {
                    stamp_nanos: (t * 1e9).round() as u64,
                    ball: Some(BallTruth {
                        centre_in_world: Vector3::new(
                            ball_distance_m - 6.0 * t,
                            0.1 * ball_distance_m,
                            1.2 - 0.2 * ball_distance_m + 2.0 * t,
                        ),
                        velocity_in_world: Vector3::new(-6.0, 0.0, 2.0),
                        radius_m: 0.0425,
                    }),
                    world_from_camera: Isometry3::from_parts(
                        Translation3::new(0.3 * t, 0.5 * t, 1.2),
                        tilt * turn * looking_along_x,
                    ),
                    illumination: 0.9,
                    shadow_depth: 0.3,
                    sensor_noise_sd_dn: 2.0,
                }
            })
            .collect()
    }

    #[test]
    fn the_vector_builds_render_the_bits_of_the_portable_one() {
        let camera = CameraIntrinsics::default();
        let widest = Renderer::new(camera, Scene::default()).unwrap();
        let builds = [
            (false, false),
            (widest.avx2, false),
            (widest.avx2, widest.avx512),
        ];
        let request = FrameRequest {
            sequence: 3,
            exposure_start_nanos: 500_000,
            exposure_end_nanos: 2_500_000,
        };
        let width = camera.width_px as usize;
        // Far, and near enough that the ball spans a third of the image and leaves it.
        for ball_distance_m in [0.35, 2.5] {
            let samples = moving_samples(ball_distance_m);
            let renders = builds.map(|(avx2, avx512)| {
                let mut renderer = widest.clone();
                (renderer.avx2, renderer.avx512) = (avx2, avx512);
                let mut pixels = vec![0u8; camera.frame_bytes()];
                renderer
                    .render(&request, &samples, width, &mut pixels)
                    .unwrap();
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                (pixels, bits(&renderer.coverage), bits(&renderer.radiance))
            });
            assert!(
                renders[0].1.iter().filter(|&&c| c != 0).count() > 1000,
                "the ball covers too little to test at {ball_distance_m} m"
            );
            for (build, render) in builds.iter().zip(&renders).skip(1) {
                assert!(
                    *render == renders[0],
                    "the build {build:?} differs from the portable one at {ball_distance_m} m"
                );
            }
        }
    }
}
