//! Photo-like shading of the camera rays (`make_dataset --rgb`): the same scene and the same
//! hits as the class images, coloured like a photo so that segmenting it is a real task.
//!
//! Per-class base colours with variation per object, Lambert shading by the surface normal
//! under a sun that changes per frame, window and glass patterns on buildings and vehicles,
//! texture noise fixed to the world, haze with distance, a sky gradient with a sun glow, and
//! a little sensor noise. No cast shadows (one ray per pixel). Everything is a function of
//! (seed, frame index, hit), so it is as deterministic as the class images.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::classes::{cam, Class};
use super::scene::{Ground, Object};

/// A frame's light and camera response.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun (vehicle frame).
    pub sun: DVec3,
    pub sun_gain: f64,
    pub ambient: f64,
    pub sky_top: [f64; 3],
    pub sky_horizon: [f64; 3],
    /// Distance (m) at which haze covers 63 % of a surface.
    pub haze: f64,
    /// Colour balance multiplied into every surface.
    pub tint: [f64; 3],
    /// Salt of the per-object colour choice and the noise.
    pub salt: u64,
}

impl Lighting {
    /// The light of frame `index` of seed `seed` (its own RNG stream: the scene of the frame
    /// does not depend on whether RGB images are made).
    pub fn random(seed: u64, index: u64) -> Lighting {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_0F11_6874);
        rng.set_stream(index);
        let az = rng.random_range(0.0..std::f64::consts::TAU);
        let el = rng.random_range(15f64..65.0).to_radians();
        let overcast = rng.random_range(0.0..1.0f64).powi(2);
        let warm: f64 = rng.random_range(-0.06..0.06);
        let blue = [0.33, 0.52, 0.82];
        let grey = [0.68, 0.70, 0.73];
        let mix = |a: [f64; 3], b: [f64; 3], t: f64| {
            [
                a[0] + (b[0] - a[0]) * t,
                a[1] + (b[1] - a[1]) * t,
                a[2] + (b[2] - a[2]) * t,
            ]
        };
        let sky_top = mix(blue, grey, overcast);
        Lighting {
            sun: DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()),
            sun_gain: rng.random_range(0.55..0.85) * (1.0 - 0.7 * overcast),
            ambient: rng.random_range(0.35..0.5) + 0.25 * overcast,
            sky_top,
            sky_horizon: mix(
                mix(sky_top, [0.85, 0.87, 0.9], 0.6),
                [0.9, 0.8, 0.7],
                warm.max(0.0) * 3.0,
            ),
            haze: rng.random_range(120.0..500.0) * (1.0 - 0.5 * overcast),
            tint: [1.0 + warm, 1.0, 1.0 - warm],
            salt: rng.random(),
        }
    }
}

/// A hash of integers to [0, 1).
#[inline]
fn hash(a: u64, b: i64, c: i64, d: i64) -> f64 {
    let mut x = a ^ (b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x ^= (c as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    x ^= (d as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 27;
    x = x.wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^= x >> 31;
    (x >> 11) as f64 / (1u64 << 53) as f64
}

/// Texture noise in [-1, 1] fixed to the world: two octaves of cell noise.
#[inline]
fn texture(salt: u64, p: DVec3) -> f64 {
    let coarse = hash(
        salt,
        (p.x * 2.0).floor() as i64,
        (p.y * 2.0).floor() as i64,
        (p.z * 2.0).floor() as i64,
    );
    let fine = hash(
        salt ^ 1,
        (p.x * 12.0).floor() as i64,
        (p.y * 12.0).floor() as i64,
        (p.z * 12.0).floor() as i64,
    );
    (coarse - 0.5) * 1.2 + (fine - 0.5) * 0.8
}

// Albedos (RGB in [0, 1]), three a line.
#[rustfmt::skip]
const CAR_PAINTS: [[f64; 3]; 9] = [
    [0.85, 0.85, 0.86], [0.08, 0.08, 0.09], [0.55, 0.56, 0.58],
    [0.35, 0.35, 0.37], [0.60, 0.08, 0.07], [0.10, 0.18, 0.45],
    [0.12, 0.25, 0.15], [0.70, 0.65, 0.55], [0.25, 0.45, 0.70],
];
#[rustfmt::skip]
const FACADES: [[f64; 3]; 6] = [
    [0.75, 0.68, 0.55], [0.55, 0.55, 0.56], [0.55, 0.30, 0.22],
    [0.80, 0.80, 0.77], [0.62, 0.50, 0.40], [0.40, 0.42, 0.45],
];
#[rustfmt::skip]
const CLOTHES: [[f64; 3]; 7] = [
    [0.10, 0.10, 0.12], [0.20, 0.25, 0.45], [0.55, 0.10, 0.10],
    [0.75, 0.75, 0.72], [0.35, 0.30, 0.20], [0.15, 0.35, 0.20],
    [0.60, 0.50, 0.20],
];
#[rustfmt::skip]
const GREENS: [[f64; 3]; 4] = [
    [0.20, 0.33, 0.10], [0.26, 0.40, 0.14], [0.16, 0.28, 0.12],
    [0.32, 0.42, 0.16],
];

/// Base colour of object `k` of the scene: a class colour picked per object, with a small
/// per-object jitter.
pub fn object_albedo(o: &Object, k: usize, salt: u64) -> [f64; 3] {
    let pick =
        |list: &[[f64; 3]], h: f64| list[((h * list.len() as f64) as usize).min(list.len() - 1)];
    let h = hash(salt, k as i64, 7, 0);
    let base = match o.color {
        c if c == cam::BUILDING => pick(&FACADES, h),
        c if c == cam::WALL => [0.60, 0.58, 0.54],
        c if c == cam::FENCE => {
            if h < 0.5 {
                [0.50, 0.38, 0.25]
            } else {
                [0.45, 0.47, 0.45]
            }
        }
        c if c == cam::GUARD_RAIL => [0.70, 0.71, 0.73],
        c if c == cam::POLE => [0.45, 0.45, 0.47],
        c if c == cam::TRAFFIC_SIGN => pick(
            &[
                [0.90, 0.85, 0.10],
                [0.15, 0.30, 0.75],
                [0.85, 0.15, 0.12],
                [0.92, 0.92, 0.92],
            ],
            h,
        ),
        c if c == cam::TRAFFIC_LIGHT => [0.15, 0.15, 0.12],
        c if c == cam::RIDER => pick(&CLOTHES, h),
        c if c == cam::MOTORCYCLE => pick(
            &[[0.08, 0.08, 0.08], [0.60, 0.08, 0.07], [0.55, 0.56, 0.58]],
            h,
        ),
        c if c == cam::BICYCLE => pick(
            &[[0.10, 0.10, 0.10], [0.20, 0.30, 0.60], [0.70, 0.70, 0.70]],
            h,
        ),
        _ => match o.class {
            Class::Car => pick(&CAR_PAINTS, h),
            Class::Truck => pick(
                &[
                    [0.85, 0.85, 0.84],
                    [0.80, 0.65, 0.10],
                    [0.55, 0.10, 0.08],
                    [0.25, 0.30, 0.40],
                ],
                h,
            ),
            Class::Bus => pick(
                &[
                    [0.85, 0.75, 0.10],
                    [0.85, 0.85, 0.84],
                    [0.70, 0.12, 0.10],
                    [0.15, 0.30, 0.55],
                ],
                h,
            ),
            Class::Person => pick(&CLOTHES, h),
            Class::Vegetation => pick(&GREENS, h),
            _ => [0.30, 0.30, 0.30],
        },
    };
    let j = |i: i64| 1.0 + (hash(salt, k as i64, i, 1) - 0.5) * 0.16;
    [base[0] * j(0), base[1] * j(1), base[2] * j(2)]
}

fn ground_albedo(g: Ground) -> [f64; 3] {
    match g {
        Ground::Road => [0.27, 0.27, 0.29],
        Ground::Sidewalk => [0.62, 0.60, 0.57],
        Ground::Parking => [0.42, 0.41, 0.41],
        Ground::Terrain => [0.40, 0.50, 0.24],
        Ground::Vegetation => [0.22, 0.36, 0.13],
    }
}

/// What a camera ray hit, for shading.
pub(crate) struct Hit<'a> {
    pub object: Option<(&'a Object, [f64; 3])>,
    pub ground: Ground,
    pub point: DVec3,
    pub normal: DVec3,
    /// Hit point in the object's frame (for patterns); unused for the ground.
    pub local: [f64; 3],
    /// Index of the box face's axis in the object's frame (0, 1: walls, 2: top/bottom).
    pub axis: usize,
    pub distance: f64,
}

impl Lighting {
    /// Colour of a ray that hit something.
    pub(crate) fn shade(&self, hit: &Hit, pixel: (usize, usize)) -> [u8; 3] {
        let (albedo, tex_amp) = match hit.object {
            Some((o, albedo)) => (self.pattern(o, albedo, hit), 0.05),
            None => (
                ground_albedo(hit.ground),
                if hit.ground == Ground::Road {
                    0.06
                } else {
                    0.10
                },
            ),
        };
        let lambert = hit.normal.dot(self.sun).max(0.0);
        let light = self.ambient * (0.75 + 0.25 * hit.normal.z.max(0.0)) + self.sun_gain * lambert;
        let noise = 1.0 + tex_amp * texture(self.salt, hit.point);
        let fog = 1.0 - (-hit.distance / self.haze).exp();
        let mut c = [0.0; 3];
        for i in 0..3 {
            let surf = albedo[i] * light * noise * self.tint[i];
            c[i] = surf * (1.0 - fog) + self.sky_horizon[i] * fog;
        }
        self.finish(c, pixel)
    }

    /// Windows on buildings, glass on vehicles, a face on persons: darker bands on the walls.
    fn pattern(&self, o: &Object, albedo: [f64; 3], hit: &Hit) -> [f64; 3] {
        let glass = [0.12, 0.15, 0.19];
        let h = o.z1 - o.z0;
        let zrel = (hit.point.z - o.z0) / h.max(1e-6);
        if hit.axis == 2 {
            return albedo;
        }
        let along = if hit.axis == 0 {
            hit.local[1]
        } else {
            hit.local[0]
        };
        match o.class {
            Class::Obstacle if o.color == cam::BUILDING && h > 4.0 => {
                let fz = (hit.point.z / 3.0).fract();
                let fa = (along / 2.6).rem_euclid(1.0);
                if hit.point.z > 1.0 && (0.35..0.75).contains(&fz) && (0.25..0.75).contains(&fa) {
                    glass
                } else {
                    albedo
                }
            }
            Class::Car | Class::Truck | Class::Bus if zrel > 0.6 && zrel < 0.92 => {
                // Glass band, with pillars at the corners.
                let half = if hit.axis == 0 {
                    o.rect.half_wid
                } else {
                    o.rect.half_len
                };
                if along.abs() < half - 0.25 {
                    glass
                } else {
                    albedo
                }
            }
            Class::Person if zrel > 0.86 => [0.72, 0.55, 0.45],
            _ => albedo,
        }
    }

    /// Colour of a ray that hit nothing.
    pub(crate) fn sky(&self, dir: DVec3, pixel: (usize, usize)) -> [u8; 3] {
        let d = dir.normalize();
        let e = d.z.max(0.0).sqrt();
        let glow = d.dot(self.sun).max(0.0).powi(48) * 0.6;
        let mut c = [0.0; 3];
        for i in 0..3 {
            c[i] = self.sky_horizon[i] + (self.sky_top[i] - self.sky_horizon[i]) * e + glow;
        }
        self.finish(c, pixel)
    }

    fn finish(&self, c: [f64; 3], pixel: (usize, usize)) -> [u8; 3] {
        let n = (hash(self.salt ^ 2, pixel.0 as i64, pixel.1 as i64, 3) - 0.5) * 0.03;
        let q = |x: f64| ((x + n).clamp(0.0, 1.0) * 255.0).round() as u8;
        [q(c[0]), q(c[1]), q(c[2])]
    }
}
