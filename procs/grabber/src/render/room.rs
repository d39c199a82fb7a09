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

    /// [`Texture::sample`] at four points, bit for bit.
    #[inline]
    fn sample4(&self, u_m: [f32; 4], v_m: [f32; 4]) -> [f32; 4] {
        let (max_u, max_v) = ((self.width - 1) as f32, (self.height - 1) as f32);
        let fu = u_m.map(|u| ((u - self.origin_u_m) * self.texels_per_m - 0.5).clamp(0.0, max_u));
        let fv = v_m.map(|v| ((v - self.origin_v_m) * self.texels_per_m - 0.5).clamp(0.0, max_v));
        // Clamped to the texture, so the conversions neither saturate nor differ from `as usize`.
        let (last_u, last_v) = (self.width as i32 - 2, self.height as i32 - 2);
        let iu = fu.map(|f| (f as i32).min(last_u));
        let iv = fv.map(|f| (f as i32).min(last_v));
        let wu: [f32; 4] = core::array::from_fn(|k| fu[k] - iu[k] as f32);
        let wv: [f32; 4] = core::array::from_fn(|k| fv[k] - iv[k] as f32);
        core::array::from_fn(|k| {
            let row = iv[k] as usize * self.width + iu[k] as usize;
            let top = &self.albedo[row..row + 2];
            let bottom = &self.albedo[row + self.width..row + self.width + 2];
            let top = top[0] + wu[k] * (top[1] - top[0]);
            let bottom = bottom[0] + wu[k] * (bottom[1] - bottom[0]);
            top + wv[k] * (bottom - top)
        })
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

    /// Shades a run of pixels on one face into `out`, as `gain·(radiance + depth·shadowed)`
    /// (see [`RoomHit`]): pixel `k` sees the point `left + w·(right − left)`, `w = k·w_step`.
    ///
    /// The same arithmetic as [`PaintedRoom::shade`] at each interpolated point, so the values
    /// are bit for bit those of a per-pixel call; the face is looked up once per run, and only
    /// the three coordinates the shading reads are interpolated.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn shade_run(
        &self,
        face: usize,
        left: [f32; 3],
        right: [f32; 3],
        w_step: f32,
        gain: f32,
        depth: f32,
        out: &mut [f32],
    ) {
        let face = &self.faces[face];
        let (au, av) = (face.axis_u, face.axis_v);
        let (u0, du) = (left[au], right[au] - left[au]);
        let (v0, dv) = (left[av], right[av] - left[av]);
        let (x0, dx) = (left[0], right[0] - left[0]);
        let direct = self.direct * face.lambert;
        let lit = self.ambient + direct;
        let mut chunks = out.chunks_exact_mut(4);
        let mut first = 0;
        for chunk in &mut chunks {
            // Four pixels in stages of equal arithmetic per lane, which the compiler vectorises;
            // only the texel and table reads stay scalar.
            let w: [f32; 4] = core::array::from_fn(|k| (first + k) as f32 * w_step);
            let albedo = face
                .texture
                .sample4(w.map(|w| u0 + w * du), w.map(|w| v0 + w * dv));
            let band = self.band_tabulated4(w.map(|w| x0 + w * dx));
            for k in 0..4 {
                chunk[k] = gain * (albedo[k] * lit + depth * (-albedo[k] * direct * band[k]));
            }
            first += 4;
        }
        for (k, value) in chunks.into_remainder().iter_mut().enumerate() {
            let w = (first + k) as f32 * w_step;
            let albedo = face.texture.sample(u0 + w * du, v0 + w * dv);
            let band = self.band_tabulated(x0 + w * dx);
            *value = gain * (albedo * lit + depth * (-albedo * direct * band));
        }
    }

    /// [`PaintedRoom::band_tabulated`] at four abscissae.
    #[inline]
    fn band_tabulated4(&self, x_m: [f32; 4]) -> [f32; 4] {
        let last = (self.band_table.len() - 2) as f32;
        let f =
            x_m.map(|x| ((x - self.min_m[0]) * (1.0 / BAND_TABLE_STEP_M as f32)).clamp(0.0, last));
        // In [0, len − 2], so the conversion neither saturates nor differs from `as usize`.
        let i = f.map(|f| f as i32);
        let w: [f32; 4] = core::array::from_fn(|k| f[k] - i[k] as f32);
        core::array::from_fn(|k| {
            let pair = &self.band_table[i[k] as usize..i[k] as usize + 2];
            pair[0] + w[k] * (pair[1] - pair[0])
        })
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
    fn a_shaded_run_is_bit_for_bit_the_per_pixel_shading_of_the_interpolated_points() {
        let scene = Scene {
            shadow_bands: vec![ShadowBand {
                x_min_m: 0.5,
                x_max_m: 1.5,
            }],
            ..Scene::default()
        };
        let room = PaintedRoom::paint(&scene);
        let (gain, depth, w_step) = (230.0f32, 0.4f32, 0.25f32);
        // A run across the floor, one across a wall, each crossing the band's penumbra.
        for (face, left, right) in [
            (0, [0.3f32, -0.7, 0.0], [1.9f32, -0.2, 0.0]),
            (2, [3.0f32, 1.1, 0.4], [3.0f32, -0.9, 1.7]),
        ] {
            let mut run = [0.0f32; 7];
            room.shade_run(face, left, right, w_step, gain, depth, &mut run);
            for (k, &value) in run.iter().enumerate() {
                let w = k as f32 * w_step;
                let point = core::array::from_fn(|c| left[c] + w * (right[c] - left[c]));
                let (radiance, shadowed) = room.shade(face, point);
                assert_eq!(
                    value.to_bits(),
                    (gain * (radiance + depth * shadowed)).to_bits()
                );
            }
        }
    }
}
