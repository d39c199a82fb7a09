//! The static world the camera sees behind the ball: a closed room (floor, ceiling, four walls)
//! whose albedo is painted once, procedurally and deterministically from the scene's seed, into
//! textures. A pixel's background is the albedo where its ray leaves the room, lit by the scene's
//! light; because the texture is fixed to the world, it moves in the image exactly as the camera
//! does.

use super::{Room, Scene, ShadowBand};

/// Spacing of the tabulated shadow bands (m), well below any penumbra.
const BAND_TABLE_STEP_M: f64 = 0.01;

/// A square-texel albedo map on one face of the room, sampled bilinearly.
#[derive(Debug, Clone)]
struct Texture {
    width: usize,
    height: usize,
    texels_per_m: f32,
    origin_u_m: f32,
    origin_v_m: f32,
    albedo: Vec<f32>,
}

impl Texture {
    /// Bilinear albedo at face coordinates `(u, v)` (m), clamped at the face's border.
    #[inline]
    fn sample(&self, u_m: f32, v_m: f32) -> f32 {
        // Texel i covers [i, i + 1) texels from the origin; its value sits at its centre.
        let fu =
            ((u_m - self.origin_u_m) * self.texels_per_m - 0.5).clamp(0.0, (self.width - 1) as f32);
        let fv = ((v_m - self.origin_v_m) * self.texels_per_m - 0.5)
            .clamp(0.0, (self.height - 1) as f32);
        let iu = (fu as usize).min(self.width - 2);
        let iv = (fv as usize).min(self.height - 2);
        let (wu, wv) = (fu - iu as f32, fv - iv as f32);
        let row = iv * self.width + iu;
        let a = &self.albedo;
        let top = a[row] + wu * (a[row + 1] - a[row]);
        let bottom = a[row + self.width] + wu * (a[row + self.width + 1] - a[row + self.width]);
        top + wv * (bottom - top)
    }

    /// [`Texture::sample`] at `N` points, bit for bit.
    #[inline(always)]
    fn sample_n<const N: usize>(&self, u_m: &[f32; N], v_m: &[f32; N]) -> [f32; N] {
        let (max_u, max_v) = ((self.width - 1) as f32, (self.height - 1) as f32);
        // Clamped to the texture, so the conversions neither saturate nor differ from `as usize`.
        let (last_u, last_v) = (self.width as i32 - 2, self.height as i32 - 2);
        // Plain loops: `array::map` and `from_fn` are not always inlined, and would then run
        // without the caller's vector instructions.
        let (mut iu, mut iv) = ([0i32; N], [0i32; N]);
        let (mut wu, mut wv) = ([0.0f32; N], [0.0f32; N]);
        for k in 0..N {
            let fu = ((u_m[k] - self.origin_u_m) * self.texels_per_m - 0.5).clamp(0.0, max_u);
            let fv = ((v_m[k] - self.origin_v_m) * self.texels_per_m - 0.5).clamp(0.0, max_v);
            iu[k] = (fu as i32).min(last_u);
            iv[k] = (fv as i32).min(last_v);
            wu[k] = fu - iu[k] as f32;
            wv[k] = fv - iv[k] as f32;
        }
        let mut albedo = [0.0f32; N];
        for k in 0..N {
            let (wu, wv) = (wu[k], wv[k]);
            let row = iv[k] as usize * self.width + iu[k] as usize;
            let top = &self.albedo[row..row + 2];
            let bottom = &self.albedo[row + self.width..row + self.width + 2];
            let top = top[0] + wu * (top[1] - top[0]);
            let bottom = bottom[0] + wu * (bottom[1] - bottom[0]);
            albedo[k] = top + wv * (bottom - top);
        }
        albedo
    }
}

/// One face of the room: its texture, which world axes its (u, v) are, and its Lambert factor.
#[derive(Debug, Clone)]
struct Face {
    texture: Texture,
    axis_u: usize,
    axis_v: usize,
    /// `max(0, n·l)` of the face's inward normal and the direction to the light.
    lambert: f32,
}

/// The painted room, ready to be ray cast.
#[derive(Debug, Clone)]
pub(crate) struct PaintedRoom {
    /// Faces in the order floor, ceiling, back (x max), front (x min), left (y max), right (y min).
    faces: [Face; 6],
    min_m: [f32; 3],
    max_m: [f32; 3],
    bands: Vec<ShadowBand>,
    softness_m: f32,
    /// [`PaintedRoom::band`] tabulated every centimetre across the room, for the per-pixel cast.
    band_table: Vec<f32>,
    ambient: f32,
    direct: f32,
}

/// What a ray from the camera meets in the room.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RoomHit {
    /// The radiance there relative to a white surface facing the light under nominal light,
    /// before the scene's illumination scaling.
    pub radiance: f32,
    /// The radiance a full shadow takes away there (≤ 0): under a shadow of depth `d` the
    /// radiance is `radiance + d·shadowed`.
    pub shadowed: f32,
}

/// Deterministic pseudo-random numbers for painting (SplitMix64).
pub(crate) struct SplitMix(pub u64);

impl SplitMix {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.0)
    }

    /// Uniform in [0, 1).
    pub fn next_unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_unit()
    }
}

/// The finaliser of SplitMix64: a bijective avalanche of 64 bits.
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Smooth value noise in [−0.5, 0.5] with features of about `scale_m`.
fn value_noise(u_m: f64, v_m: f64, scale_m: f64, seed: u64) -> f64 {
    let (x, y) = (u_m / scale_m, v_m / scale_m);
    let (ix, iy) = (x.floor(), y.floor());
    let (fx, fy) = (x - ix, y - iy);
    let lattice = |dx: i64, dy: i64| {
        let h = mix64(
            seed ^ ((ix as i64 + dx) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ ((iy as i64 + dy) as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
        );
        (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    // Smoothstep weights: continuous slope across lattice cells, so no visible grid.
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let top = lattice(0, 0) + sx * (lattice(1, 0) - lattice(0, 0));
    let bottom = lattice(0, 1) + sx * (lattice(1, 1) - lattice(0, 1));
    top + sy * (bottom - top)
}

/// Fraction of the interval `[a0, a1]` covered by `[b0, b1]`.
fn overlap(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
    ((a1.min(b1) - a0.max(b0)) / (a1 - a0)).clamp(0.0, 1.0)
}

/// How a face is painted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Finish {
    /// Tiles with grout lines.
    Tiles,
    /// Plaster with posters, boards and bars on it.
    Cluttered,
    /// Plain, faintly mottled.
    Plain,
}

struct FaceSpec {
    axis_u: usize,
    axis_v: usize,
    normal: [f64; 3],
    finish: Finish,
    texel_m: f64,
}

impl PaintedRoom {
    /// Paints every face of `scene`'s room.
    pub fn paint(scene: &Scene) -> Self {
        let Room {
            min_x_m,
            max_x_m,
            half_width_m,
            height_m,
            floor_height_m,
        } = scene.room;
        let min_m = [min_x_m, -half_width_m, floor_height_m];
        let max_m = [max_x_m, half_width_m, floor_height_m + height_m];
        let fine = scene.texel_m;
        let specs = [
            // Texture rows run along the direction image rows sweep each face (world y on the
            // floor and ceiling, seen lengthwise), so a row of pixels reads contiguous memory.
            (0.0, 0.0, 1.0, Finish::Tiles, 1usize, 0usize, fine),
            (0.0, 0.0, -1.0, Finish::Plain, 1, 0, 4.0 * fine),
            (-1.0, 0.0, 0.0, Finish::Cluttered, 1, 2, fine),
            (1.0, 0.0, 0.0, Finish::Cluttered, 1, 2, fine),
            (0.0, -1.0, 0.0, Finish::Cluttered, 0, 2, fine),
            (0.0, 1.0, 0.0, Finish::Cluttered, 0, 2, fine),
        ]
        .map(|(nx, ny, nz, finish, axis_u, axis_v, texel_m)| FaceSpec {
            axis_u,
            axis_v,
            normal: [nx, ny, nz],
            finish,
            texel_m,
        });
        let light = scene.light.towards_light_in_world.normalize();
        let faces = core::array::from_fn(|i| {
            let spec = &specs[i];
            let lambert =
                (spec.normal[0] * light.x + spec.normal[1] * light.y + spec.normal[2] * light.z)
                    .max(0.0);
            Face {
                texture: paint_face(scene, spec, i as u64, &min_m, &max_m),
                axis_u: spec.axis_u,
                axis_v: spec.axis_v,
                lambert: lambert as f32,
            }
        });
        let mut room = Self {
            faces,
            min_m: min_m.map(|v| v as f32),
            max_m: max_m.map(|v| v as f32),
            bands: scene.shadow_bands.clone(),
            softness_m: scene.shadow_softness_m as f32,
            band_table: Vec::new(),
            ambient: scene.light.ambient as f32,
            direct: scene.light.direct as f32,
        };
        let cells = ((max_m[0] - min_m[0]) / BAND_TABLE_STEP_M).ceil() as usize + 2;
        room.band_table = (0..cells)
            .map(|i| room.band((min_m[0] + i as f64 * BAND_TABLE_STEP_M) as f32))
            .collect();
        room
    }

    /// [`PaintedRoom::band`] interpolated from its table.
    #[inline]
    fn band_tabulated(&self, x_m: f32) -> f32 {
        let f = ((x_m - self.min_m[0]) * (1.0 / BAND_TABLE_STEP_M as f32))
            .clamp(0.0, (self.band_table.len() - 2) as f32);
        let i = f as usize;
        let w = f - i as f32;
        self.band_table[i] + w * (self.band_table[i + 1] - self.band_table[i])
    }

    /// Casts the ray `origin + t·direction` (t > 0) from inside the room to where it leaves it.
    #[inline]
    pub fn cast(&self, origin: [f32; 3], direction: [f32; 3]) -> RoomHit {
        let (face, point_in_world) = self.exit(origin, direction);
        let (radiance, shadowed) = self.shade(face, point_in_world);
        RoomHit { radiance, shadowed }
    }

    /// The face (an index for [`PaintedRoom::shade`]) and the point where the ray
    /// `origin + t·direction`, t > 0, leaves the room.
    #[inline]
    pub fn exit(&self, origin: [f32; 3], direction: [f32; 3]) -> (usize, [f32; 3]) {
        // From inside a box the ray leaves through the nearest of the three planes it heads to.
        let mut best_t = f32::INFINITY;
        let mut best_face = 0;
        for axis in 0..3 {
            let d = direction[axis];
            let (bound, face) = if d > 0.0 {
                (self.max_m[axis], [2, 4, 1][axis])
            } else {
                (self.min_m[axis], [3, 5, 0][axis])
            };
            let t = (bound - origin[axis]) / d;
            if t > 0.0 && t < best_t {
                best_t = t;
                best_face = face;
            }
        }
        if !best_t.is_finite() {
            best_t = 0.0;
        }
        (
            best_face,
            [
                origin[0] + best_t * direction[0],
                origin[1] + best_t * direction[1],
                origin[2] + best_t * direction[2],
            ],
        )
    }

    /// Radiance at a point of a face, and what a full shadow takes from it (see [`RoomHit`]).
    #[inline]
    pub fn shade(&self, face: usize, point_in_world: [f32; 3]) -> (f32, f32) {
        let face = &self.faces[face];
        let albedo = face
            .texture
            .sample(point_in_world[face.axis_u], point_in_world[face.axis_v]);
        let direct = self.direct * face.lambert;
        let band = self.band_tabulated(point_in_world[0]);
        (albedo * (self.ambient + direct), -albedo * direct * band)
    }

    /// Which world axes a face's texture coordinates (u, v) are.
    #[inline]
    pub fn face_axes(&self, face: usize) -> (usize, usize) {
        (self.faces[face].axis_u, self.faces[face].axis_v)
    }

    /// Shades a run of pixels on one face into `out`, as `gain·(radiance + depth·shadowed)`
    /// (see [`RoomHit`]): pixel `k` sees the point of face coordinates `(u_m[k], v_m[k])`
    /// (axes [`PaintedRoom::face_axes`]) and world abscissa `x_m[k]`.
    ///
    /// The same arithmetic as [`PaintedRoom::shade`] at each point, so the values are bit for
    /// bit those of a per-pixel call; the face is looked up once per run.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn shade_row(
        &self,
        face: usize,
        u_m: &[f32],
        v_m: &[f32],
        x_m: &[f32],
        gain: f32,
        depth: f32,
        out: &mut [f32],
    ) {
        // Eight lanes: one AVX2 register of f32.
        const LANES: usize = 8;
        let face = &self.faces[face];
        let direct = self.direct * face.lambert;
        let lit = self.ambient + direct;
        let n = out.len().min(u_m.len()).min(v_m.len()).min(x_m.len());
        let (out, out_tail) = out[..n].as_chunks_mut::<LANES>();
        let (u_m, u_tail) = u_m[..n].as_chunks::<LANES>();
        let (v_m, v_tail) = v_m[..n].as_chunks::<LANES>();
        let (x_m, x_tail) = x_m[..n].as_chunks::<LANES>();
        #[cfg(target_arch = "x86_64")]
        let wide_done = std::arch::is_x86_feature_detected!("avx2") && {
            // SAFETY: the CPU supports AVX2.
            unsafe { self.shade_chunks_avx2(face, u_m, v_m, x_m, gain, depth, out) };
            true
        };
        #[cfg(not(target_arch = "x86_64"))]
        let wide_done = false;
        if !wide_done {
            self.shade_chunks(face, u_m, v_m, x_m, gain, depth, out);
        }
        for (((value, &u), &v), &x) in out_tail.iter_mut().zip(u_tail).zip(v_tail).zip(x_tail) {
            let albedo = face.texture.sample(u, v);
            let band = self.band_tabulated(x);
            *value = gain * (albedo * lit + depth * (-albedo * direct * band));
        }
    }

    /// The whole chunks of [`PaintedRoom::shade_row`], portably.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn shade_chunks<const N: usize>(
        &self,
        face: &Face,
        u_m: &[[f32; N]],
        v_m: &[[f32; N]],
        x_m: &[[f32; N]],
        gain: f32,
        depth: f32,
        out: &mut [[f32; N]],
    ) {
        let direct = self.direct * face.lambert;
        let lit = self.ambient + direct;
        for (((chunk, u), v), x) in out.iter_mut().zip(u_m).zip(v_m).zip(x_m) {
            // Pixels in stages of equal arithmetic per lane, which the compiler vectorises;
            // only the texel and table reads stay scalar.
            let albedo = face.texture.sample_n(u, v);
            let band = self.band_tabulated_n(x);
            for k in 0..N {
                chunk[k] = gain * (albedo[k] * lit + depth * (-albedo[k] * direct * band[k]));
            }
        }
    }

    /// [`PaintedRoom::shade_chunks`] with AVX2: eight lanes, the texel and table reads gathered.
    /// Every operation is the scalar one, rounded alike (no fused multiply-adds), so the values
    /// are the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn shade_chunks_avx2(
        &self,
        face: &Face,
        u_m: &[[f32; 8]],
        v_m: &[[f32; 8]],
        x_m: &[[f32; 8]],
        gain: f32,
        depth: f32,
        out: &mut [[f32; 8]],
    ) {
        use std::arch::x86_64::*;
        use wide::{clamp, lerp, to_i32};
        let t = &face.texture;
        let direct = self.direct * face.lambert;
        let lit = self.ambient + direct;
        let splat = _mm256_set1_ps;
        let (origin_u, origin_v, texels_per_m) = (
            splat(t.origin_u_m),
            splat(t.origin_v_m),
            splat(t.texels_per_m),
        );
        let (half, zero) = (splat(0.5), splat(0.0));
        let (max_u, max_v) = (splat((t.width - 1) as f32), splat((t.height - 1) as f32));
        let (last_u, last_v) = (
            _mm256_set1_epi32(t.width as i32 - 2),
            _mm256_set1_epi32(t.height as i32 - 2),
        );
        let (row_step, one) = (_mm256_set1_epi32(t.width as i32), _mm256_set1_epi32(1));
        let (band_origin, band_scale) =
            (splat(self.min_m[0]), splat(1.0 / BAND_TABLE_STEP_M as f32));
        let band_last = splat((self.band_table.len() - 2) as f32);
        let (lit, direct, gain, depth) = (splat(lit), splat(direct), splat(gain), splat(depth));
        let sign = splat(-0.0);
        for (((chunk, u), v), x) in out.iter_mut().zip(u_m).zip(v_m).zip(x_m) {
            // SAFETY: each array holds the eight lanes read or written.
            let (u, v, x) = unsafe {
                (
                    _mm256_loadu_ps(u.as_ptr()),
                    _mm256_loadu_ps(v.as_ptr()),
                    _mm256_loadu_ps(x.as_ptr()),
                )
            };
            let fu = clamp(
                _mm256_sub_ps(
                    _mm256_mul_ps(_mm256_sub_ps(u, origin_u), texels_per_m),
                    half,
                ),
                zero,
                max_u,
            );
            let fv = clamp(
                _mm256_sub_ps(
                    _mm256_mul_ps(_mm256_sub_ps(v, origin_v), texels_per_m),
                    half,
                ),
                zero,
                max_v,
            );
            let iu = _mm256_min_epi32(to_i32(fu), last_u);
            let iv = _mm256_min_epi32(to_i32(fv), last_v);
            let wu = _mm256_sub_ps(fu, _mm256_cvtepi32_ps(iu));
            let wv = _mm256_sub_ps(fv, _mm256_cvtepi32_ps(iv));
            let row = _mm256_add_epi32(_mm256_mullo_epi32(iv, row_step), iu);
            let below = _mm256_add_epi32(row, row_step);
            let f = clamp(
                _mm256_mul_ps(_mm256_sub_ps(x, band_origin), band_scale),
                zero,
                band_last,
            );
            let i = to_i32(f);
            let w = _mm256_sub_ps(f, _mm256_cvtepi32_ps(i));
            // SAFETY: iu ≤ width − 2 and iv ≤ height − 2 (clamped, and a NaN gives 0), so every
            // texel index up to row + width + 1 lies in the texture; i ≤ len − 2 likewise in the
            // band table.
            let (a00, a01, a10, a11, b0, b1) = unsafe {
                let albedo = t.albedo.as_ptr();
                let table = self.band_table.as_ptr();
                (
                    _mm256_i32gather_ps::<4>(albedo, row),
                    _mm256_i32gather_ps::<4>(albedo, _mm256_add_epi32(row, one)),
                    _mm256_i32gather_ps::<4>(albedo, below),
                    _mm256_i32gather_ps::<4>(albedo, _mm256_add_epi32(below, one)),
                    _mm256_i32gather_ps::<4>(table, i),
                    _mm256_i32gather_ps::<4>(table, _mm256_add_epi32(i, one)),
                )
            };
            let albedo = lerp(lerp(a00, a01, wu), lerp(a10, a11, wu), wv);
            let band = lerp(b0, b1, w);
            // gain·(albedo·lit + depth·(−albedo·direct·band)), in the scalar code's order.
            let shadowed = _mm256_mul_ps(_mm256_mul_ps(_mm256_xor_ps(albedo, sign), direct), band);
            let value = _mm256_mul_ps(
                gain,
                _mm256_add_ps(_mm256_mul_ps(albedo, lit), _mm256_mul_ps(depth, shadowed)),
            );
            // SAFETY: `chunk` holds the eight lanes written.
            unsafe { _mm256_storeu_ps(chunk.as_mut_ptr(), value) };
        }
    }

    /// [`PaintedRoom::band_tabulated`] at `N` abscissae.
    #[inline(always)]
    fn band_tabulated_n<const N: usize>(&self, x_m: &[f32; N]) -> [f32; N] {
        let last = (self.band_table.len() - 2) as f32;
        // In [0, len − 2], so the conversion neither saturates nor differs from `as usize`.
        let (mut i, mut w) = ([0i32; N], [0.0f32; N]);
        for k in 0..N {
            let f = ((x_m[k] - self.min_m[0]) * (1.0 / BAND_TABLE_STEP_M as f32)).clamp(0.0, last);
            i[k] = f as i32;
            w[k] = f - i[k] as f32;
        }
        let mut band = [0.0f32; N];
        for k in 0..N {
            let w = w[k];
            let pair = &self.band_table[i[k] as usize..i[k] as usize + 2];
            band[k] = pair[0] + w * (pair[1] - pair[0]);
        }
        band
    }

    /// How deep inside a shadow band the world abscissa `x_m` lies: 0 outside every band, 1 in
    /// a band's core, a smooth ramp across the penumbra of width `softness`.
    #[inline]
    pub fn band(&self, x_m: f32) -> f32 {
        let mut inside = 0.0f32;
        for band in &self.bands {
            let s = self.softness_m.max(1e-6);
            let rise = smoothstep((x_m - band.x_min_m as f32) / s + 0.5);
            let fall = smoothstep((band.x_max_m as f32 - x_m) / s + 0.5);
            inside = inside.max(rise.min(fall));
        }
        inside
    }
}

/// Lane-wise AVX2 forms of the scalar steps of the shading, each bit for bit the scalar one.
#[cfg(target_arch = "x86_64")]
mod wide {
    use std::arch::x86_64::*;

    /// `x.clamp(lo, hi)`; a NaN stays NaN, as with `f32::clamp`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn clamp(x: __m256, lo: __m256, hi: __m256) -> __m256 {
        let x = _mm256_blendv_ps(x, lo, _mm256_cmp_ps::<_CMP_LT_OQ>(x, lo));
        _mm256_blendv_ps(x, hi, _mm256_cmp_ps::<_CMP_GT_OQ>(x, hi))
    }

    /// `x as i32` for `x` in `[0, 2³¹)` or NaN (0, as `as` gives).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn to_i32(x: __m256) -> __m256i {
        let ordered = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_ORD_Q>(x, x));
        _mm256_and_si256(_mm256_cvttps_epi32(x), ordered)
    }

    /// `a + w·(b − a)`, each step rounded as in the scalar code.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn lerp(a: __m256, b: __m256, w: __m256) -> __m256 {
        _mm256_add_ps(a, _mm256_mul_ps(w, _mm256_sub_ps(b, a)))
    }
}

/// 0 below 0, 1 above 1, a cubic with flat ends between.
#[inline]
fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

fn paint_face(
    scene: &Scene,
    spec: &FaceSpec,
    face_index: u64,
    min_m: &[f64; 3],
    max_m: &[f64; 3],
) -> Texture {
    let (u0, u1) = (min_m[spec.axis_u], max_m[spec.axis_u]);
    let (v0, v1) = (min_m[spec.axis_v], max_m[spec.axis_v]);
    let width = (((u1 - u0) / spec.texel_m).ceil() as usize).max(2);
    let height = (((v1 - v0) / spec.texel_m).ceil() as usize).max(2);
    let seed = mix64(scene.seed ^ mix64(face_index + 1));
    let texel = spec.texel_m;
    let mut albedo = vec![0.0f32; width * height];
    for j in 0..height {
        let v = v0 + (j as f64 + 0.5) * texel;
        for i in 0..width {
            let u = u0 + (i as f64 + 0.5) * texel;
            let value = match spec.finish {
                Finish::Tiles => tile_albedo(u, v, texel, seed),
                Finish::Cluttered => {
                    0.45 + 0.16 * value_noise(u, v, 0.7, seed)
                        + 0.06 * value_noise(u, v, 0.09, seed ^ 1)
                }
                Finish::Plain => 0.55 + 0.08 * value_noise(u, v, 1.5, seed),
            };
            albedo[j * width + i] = value as f32;
        }
    }
    if spec.finish == Finish::Cluttered {
        let mut rng = SplitMix(seed ^ 0xC1u64);
        for k in 0..scene.clutter_per_wall {
            // Every third item is a long thin bar (a pipe, a shelf edge), the rest boards and
            // posters; their edges are painted with the fraction of each texel they cover.
            let (w, h) = if k % 3 == 2 {
                if rng.next_unit() < 0.5 {
                    (rng.range(0.6, 3.0), rng.range(0.025, 0.07))
                } else {
                    (rng.range(0.025, 0.07), rng.range(0.6, 2.5))
                }
            } else {
                (rng.range(0.12, 1.3), rng.range(0.1, 1.4))
            };
            let cu = rng.range(u0, u1);
            let cv = rng.range(v0 + 0.1, v1 - 0.1);
            let shade = rng.range(0.08, 0.85) as f32;
            paint_rect(
                &mut albedo,
                width,
                texel,
                u0,
                v0,
                [cu - w / 2.0, cu + w / 2.0],
                [cv - h / 2.0, cv + h / 2.0],
                shade,
            );
        }
    }
    // Contrast 0 leaves a uniform albedo (the face's mean), 1 the painting as is.
    let mean = albedo.iter().map(|&a| a as f64).sum::<f64>() / albedo.len() as f64;
    let contrast = scene.texture_contrast as f32;
    for a in &mut albedo {
        *a = (mean as f32 + contrast * (*a - mean as f32)).clamp(0.0, 1.0);
    }
    Texture {
        width,
        height,
        texels_per_m: (1.0 / texel) as f32,
        origin_u_m: u0 as f32,
        origin_v_m: v0 as f32,
        albedo,
    }
}

/// Floor tiles of 0.5 m, each of its own grey, with 1 cm grout lines and a fine mottle.
fn tile_albedo(u: f64, v: f64, texel: f64, seed: u64) -> f64 {
    const TILE_M: f64 = 0.5;
    const GROUT_M: f64 = 0.01;
    let (iu, iv) = ((u / TILE_M).floor(), (v / TILE_M).floor());
    let tile = mix64(seed ^ (iu as i64 as u64).wrapping_mul(31) ^ (iv as i64 as u64) << 20);
    let tile_grey = 0.28 + 0.14 * ((tile >> 11) as f64 / (1u64 << 53) as f64);
    // Grout coverage of this texel: overlap of the texel with the grout strip at either edge.
    let grout = |x: f64| {
        let local = x - (x / TILE_M).round() * TILE_M; // distance to the nearest tile edge
        overlap(
            local - texel / 2.0,
            local + texel / 2.0,
            -GROUT_M / 2.0,
            GROUT_M / 2.0,
        )
    };
    let g = grout(u).max(grout(v));
    let surface = tile_grey + 0.05 * value_noise(u, v, 0.04, seed ^ 2);
    surface + g * (0.16 - surface)
}

#[allow(clippy::too_many_arguments)]
fn paint_rect(
    albedo: &mut [f32],
    width: usize,
    texel: f64,
    u0: f64,
    v0: f64,
    u_range: [f64; 2],
    v_range: [f64; 2],
    shade: f32,
) {
    let height = albedo.len() / width;
    let first = |lo: f64, origin: f64| (((lo - origin) / texel).floor().max(0.0)) as usize;
    let last = |hi: f64, origin: f64, n: usize| ((((hi - origin) / texel).ceil()) as usize).min(n);
    for j in first(v_range[0], v0)..last(v_range[1], v0, height) {
        let tv = v0 + j as f64 * texel;
        let cover_v = overlap(tv, tv + texel, v_range[0], v_range[1]);
        for i in first(u_range[0], u0)..last(u_range[1], u0, width) {
            let tu = u0 + i as f64 * texel;
            let cover = (cover_v * overlap(tu, tu + texel, u_range[0], u_range[1])) as f32;
            let a = &mut albedo[j * width + i];
            *a += cover * (shade - *a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shaded_row_is_bit_for_bit_the_per_pixel_shading_of_its_points() {
        let scene = Scene {
            shadow_bands: vec![ShadowBand {
                x_min_m: 0.5,
                x_max_m: 1.5,
            }],
            ..Scene::default()
        };
        let room = PaintedRoom::paint(&scene);
        let (gain, depth) = (230.0f32, 0.4f32);
        // A run across the floor, one across a wall, each crossing the band's penumbra; 19
        // pixels take both the wide and the one-by-one path.
        for (face, left, right) in [
            (0, [0.3f32, -0.7, 0.0], [1.9f32, -0.2, 0.0]),
            (2, [3.0f32, 1.1, 0.4], [3.0f32, -0.9, 1.7]),
        ] {
            let points: Vec<[f32; 3]> = (0..19)
                .map(|k| {
                    let w = k as f32 / 18.0;
                    core::array::from_fn(|c| left[c] + w * (right[c] - left[c]))
                })
                .collect();
            let (au, av) = room.face_axes(face);
            let coordinate = |axis: usize| points.iter().map(|p| p[axis]).collect::<Vec<_>>();
            let (u, v, x) = (coordinate(au), coordinate(av), coordinate(0));
            let mut row = [0.0f32; 19];
            room.shade_row(face, &u, &v, &x, gain, depth, &mut row);
            // The portable chunks too, where the row above took the AVX2 ones.
            let mut portable = [[0.0f32; 8]; 2];
            room.shade_chunks(
                &room.faces[face],
                u[..16].as_chunks().0,
                v[..16].as_chunks().0,
                x[..16].as_chunks().0,
                gain,
                depth,
                &mut portable,
            );
            for (k, (value, point)) in row.iter().zip(&points).enumerate() {
                let (radiance, shadowed) = room.shade(face, *point);
                let expected = (gain * (radiance + depth * shadowed)).to_bits();
                assert_eq!(value.to_bits(), expected, "pixel {k}");
                if k < 16 {
                    assert_eq!(portable[k / 8][k % 8].to_bits(), expected, "pixel {k}");
                }
            }
        }
    }
}
