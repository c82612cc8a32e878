//! Seeded particle clouds and error norms for tests, benchmarks and downstream accuracy studies.
//!
//! Distributions (all with N points, mean spacing h = (V/N)^(1/3) reported by [`Cloud::h`]):
//! * `Uniform`: the unit cube;
//! * `Helix`: a thin helical tube (a tip vortex): radius 0.5, pitch 0.5, 4 turns, tube radius 0.02,
//!   strengths along the tangent;
//! * `Sheet`: a thin curved surface (a wake sheet): z = 0.2 sin(2πx)·cos(πy) over the unit square,
//!   thickness 0.01, strengths tangent to the sheet;
//! * `Plummer`: a Plummer sphere of scale radius 0.1, truncated at 10 scale radii (strong clustering).
//!
//! The generator is a SplitMix64 stream so results are reproducible without extra dependencies.

use crate::geom::{Aabb, Mat3, Vec3};
use crate::images::Images;

/// A reproducible pseudo-random stream (SplitMix64).
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A stream with this seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// A point uniform in the unit ball.
    pub fn in_ball(&mut self) -> Vec3 {
        loop {
            let v = Vec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            if v.norm_squared() <= 1.0 {
                return v;
            }
        }
    }
}

/// A named particle distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Distribution {
    /// Unit cube.
    Uniform,
    /// Thin helical tube.
    Helix,
    /// Thin curved sheet.
    Sheet,
    /// Plummer cluster.
    Plummer,
}

impl std::str::FromStr for Distribution {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "uniform" => Ok(Self::Uniform),
            "helix" => Ok(Self::Helix),
            "sheet" => Ok(Self::Sheet),
            "plummer" => Ok(Self::Plummer),
            _ => Err(format!(
                "unknown distribution '{s}': expected uniform, helix, sheet or plummer"
            )),
        }
    }
}

impl Distribution {
    /// The lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Helix => "helix",
            Self::Sheet => "sheet",
            Self::Plummer => "plummer",
        }
    }
}

/// How vortex strengths are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strengths {
    /// What a vortex particle method produces: a smooth vorticity field sampled at the particles.
    /// Uniform cube: the Beltrami (ABC, A = B = C = 1, k = 2π) field ω = (sin kz + cos ky,
    /// sin kx + cos kz, sin ky + cos kx); helix and sheet: along the tube / the sheet (as
    /// [`cloud`]); Plummer: a swirl ω = ẑ × x/a about the axis.
    Smooth,
    /// Independent isotropic random vectors (white noise: the hardest case for relative errors,
    /// because the field largely cancels).
    Random,
}

impl std::str::FromStr for Strengths {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "smooth" => Ok(Self::Smooth),
            "random" => Ok(Self::Random),
            _ => Err(format!("unknown strengths '{s}': expected smooth or random")),
        }
    }
}

impl Strengths {
    /// The lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Smooth => "smooth",
            Self::Random => "random",
        }
    }
}

/// Generates `n` particles of `dist` from `seed` with strengths of the given kind.
pub fn cloud_with(dist: Distribution, n: usize, seed: u64, strengths: Strengths) -> Cloud {
    let mut c = cloud(dist, n, seed);
    let scale = c.volume / n.max(1) as f64;
    let mut rng = SplitMix64::new(seed ^ 0xA5A5_A5A5);
    let k = std::f64::consts::TAU;
    for (x, a) in c.positions.iter().zip(c.alpha.iter_mut()) {
        *a = match (strengths, dist) {
            (Strengths::Random, _) => rng.in_ball() * scale,
            (Strengths::Smooth, Distribution::Uniform) => {
                Vec3::new(
                    (k * x.z).sin() + (k * x.y).cos(),
                    (k * x.x).sin() + (k * x.z).cos(),
                    (k * x.y).sin() + (k * x.x).cos(),
                ) * scale
            }
            (Strengths::Smooth, Distribution::Plummer) => Vec3::new(-x.y, x.x, 0.0) * (scale / PLUMMER_SCALE),
            (Strengths::Smooth, _) => *a,
        };
    }
    c
}

/// Particles with vortex strengths and the distribution's mean spacing.
#[derive(Clone, Debug)]
pub struct Cloud {
    /// Positions.
    pub positions: Vec<Vec3>,
    /// Vortex strengths (magnitude ~ h³ so fields are O(1)-ish).
    pub alpha: Vec<Vec3>,
    /// Volume occupied by the distribution.
    pub volume: f64,
}

impl Cloud {
    /// Mean spacing h = (V/N)^(1/3).
    pub fn h(&self) -> f64 {
        (self.volume / self.positions.len().max(1) as f64).cbrt()
    }
}

/// `n` per-particle core sizes σ_p = σ·spread^u with u uniform in [−1, 1] (log-uniform between
/// σ/spread and σ·spread), from `seed`: a cloud of mixed cores for [`Sources::core_size`](crate::Sources::core_size).
pub fn spread_core_sizes(n: usize, sigma: f64, spread: f64, seed: u64) -> Vec<f64> {
    let mut rng = SplitMix64::new(seed ^ 0xC0DE);
    (0..n).map(|_| sigma * spread.powf(rng.range(-1.0, 1.0))).collect()
}

/// Per-particle core sizes graded along x: σ_p = σ·spread^(2t − 1) with t = (x_p − x_min)/(x_max −
/// x_min), from σ/spread at one end of the cloud to σ·spread at the other (a wake whose cores
/// grow downstream). Neighbours have nearly equal cores, unlike [`spread_core_sizes`].
pub fn graded_core_sizes(positions: &[Vec3], sigma: f64, spread: f64) -> Vec<f64> {
    let (lo, hi) = positions
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.x), hi.max(p.x))
        });
    let width = if hi > lo { hi - lo } else { 1.0 };
    positions
        .iter()
        .map(|p| sigma * spread.powf(2.0 * (p.x - lo) / width - 1.0))
        .collect()
}

const HELIX_RADIUS: f64 = 0.5;
const HELIX_PITCH: f64 = 0.5;
const HELIX_TURNS: f64 = 4.0;
const HELIX_TUBE: f64 = 0.02;
const SHEET_AMPLITUDE: f64 = 0.2;
const SHEET_THICKNESS: f64 = 0.01;
const PLUMMER_SCALE: f64 = 0.1;

/// Generates `n` particles of `dist` from `seed`: tangent strengths for the helix and the sheet,
/// isotropic random strengths for the uniform cube and the Plummer sphere (see [`cloud_with`]).
pub fn cloud(dist: Distribution, n: usize, seed: u64) -> Cloud {
    let mut rng = SplitMix64::new(seed);
    let mut positions = Vec::with_capacity(n);
    let mut alpha = Vec::with_capacity(n);
    let volume = match dist {
        Distribution::Uniform => 1.0,
        Distribution::Helix => {
            let length = HELIX_TURNS * (std::f64::consts::TAU * HELIX_RADIUS).hypot(HELIX_PITCH);
            std::f64::consts::PI * HELIX_TUBE * HELIX_TUBE * length
        }
        Distribution::Sheet => SHEET_THICKNESS,
        Distribution::Plummer => 4.0 / 3.0 * std::f64::consts::PI * PLUMMER_SCALE.powi(3),
    };
    let scale = volume / n.max(1) as f64;
    for _ in 0..n {
        let (x, t) = match dist {
            Distribution::Uniform => {
                let x = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
                (x, rng.in_ball())
            }
            Distribution::Helix => helix_point(&mut rng),
            Distribution::Sheet => sheet_point(&mut rng),
            Distribution::Plummer => plummer_point(&mut rng),
        };
        positions.push(x);
        alpha.push(t * scale);
    }
    Cloud {
        positions,
        alpha,
        volume,
    }
}

fn helix_point(rng: &mut SplitMix64) -> (Vec3, Vec3) {
    let phi = rng.range(0.0, std::f64::consts::TAU * HELIX_TURNS);
    let k = HELIX_PITCH / std::f64::consts::TAU;
    let c = Vec3::new(HELIX_RADIUS * phi.cos(), HELIX_RADIUS * phi.sin(), k * phi);
    let tangent = Vec3::new(-HELIX_RADIUS * phi.sin(), HELIX_RADIUS * phi.cos(), k).normalize();
    let offset = rng.in_ball() * HELIX_TUBE;
    let offset = offset - tangent * tangent.dot(&offset);
    (c + offset, tangent * (1.0 + 0.1 * rng.range(-1.0, 1.0)))
}

fn sheet_point(rng: &mut SplitMix64) -> (Vec3, Vec3) {
    let (x, y) = (rng.uniform(), rng.uniform());
    let tau = std::f64::consts::TAU;
    let pi = std::f64::consts::PI;
    let z = SHEET_AMPLITUDE * (tau * x).sin() * (pi * y).cos();
    let dzdx = SHEET_AMPLITUDE * tau * (tau * x).cos() * (pi * y).cos();
    let dzdy = -SHEET_AMPLITUDE * pi * (tau * x).sin() * (pi * y).sin();
    let normal = Vec3::new(-dzdx, -dzdy, 1.0).normalize();
    let along_y = Vec3::new(0.0, 1.0, dzdy).normalize();
    let p = Vec3::new(x, y, z) + normal * (SHEET_THICKNESS * rng.range(-0.5, 0.5));
    (p, along_y * (1.0 + 0.2 * rng.range(-1.0, 1.0)))
}

fn plummer_point(rng: &mut SplitMix64) -> (Vec3, Vec3) {
    loop {
        // Inverse of the cumulative mass m(r) = r³/(r² + a²)^(3/2).
        let m: f64 = rng.range(1e-6, 1.0);
        let r = PLUMMER_SCALE / (m.powf(-2.0 / 3.0) - 1.0).sqrt();
        if r <= 10.0 * PLUMMER_SCALE {
            let dir = rng.in_ball().normalize();
            return (dir * r, rng.in_ball());
        }
    }
}

/// The median of `values` (the mean of the middle two for an even count; NaN when empty), for
/// timings on a noisy machine.
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Relative L2 error ‖a − b‖₂ / ‖b‖₂ of vector fields (b is the reference).
pub fn rel_l2_vec(a: &[Vec3], b: &[Vec3]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_squared()).sum();
    let den: f64 = b.iter().map(|y| y.norm_squared()).sum();
    if den == 0.0 { num.sqrt() } else { (num / den).sqrt() }
}

/// Relative L2 (Frobenius) error of matrix fields (b is the reference).
pub fn rel_l2_mat(a: &[Mat3], b: &[Mat3]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_squared()).sum();
    let den: f64 = b.iter().map(|y| y.norm_squared()).sum();
    if den == 0.0 { num.sqrt() } else { (num / den).sqrt() }
}

/// Images placed around a cloud as a benchmark scene, from a spec such as `rot:5`, `rot:5:x`,
/// `mirror:z`, `lattice:x:1` or a `+`-joined combination (`rot:5+mirror:z`); `none` is no images.
///
/// * `rot:Z[:axis]`: Z-fold rotation about a line along `axis` (x, y or z; default z) placed so
///   that the cloud's bounding sphere just fits in its 2π/Z wedge, so neighbouring copies touch, as
///   a propeller's blades do.
/// * `mirror:axis`: the plane normal to `axis` touching the cloud's bounding box from below.
/// * `lattice:axis:c`: copies translated by n·L along `axis`, |n| ≤ c, L the box length (copies
///   touch).
pub fn images_around(spec: &str, positions: &[Vec3]) -> Result<Images, String> {
    let mut bbox = Aabb::empty();
    for x in positions {
        bbox.grow([x.x, x.y, x.z]);
    }
    let (lo, hi) = if bbox.is_empty() {
        (Vec3::zeros(), Vec3::zeros())
    } else {
        (Vec3::from(bbox.min), Vec3::from(bbox.max))
    };
    let centre = (lo + hi) * 0.5;
    let radius = positions
        .iter()
        .map(|x| (x - centre).norm())
        .fold(0.0, f64::max)
        .max(1e-300);
    let axis_of = |s: Option<&str>| -> Result<usize, String> {
        match s.unwrap_or("z") {
            "x" => Ok(0),
            "y" => Ok(1),
            "z" => Ok(2),
            other => Err(format!("unknown axis '{other}': expected x, y or z")),
        }
    };
    let unit = |i: usize| {
        let mut e = Vec3::zeros();
        e[i] = 1.0;
        e
    };
    let mut out = Images::none();
    if spec == "none" {
        return Ok(out);
    }
    for part in spec.split('+') {
        let fields: Vec<&str> = part.split(':').collect();
        let im = match fields.as_slice() {
            ["rot", z, rest @ ..] if rest.len() <= 1 => {
                let z: usize = z.parse().map_err(|_| format!("bad copy count in '{part}'"))?;
                let a = axis_of(rest.first().copied())?;
                let half_angle = std::f64::consts::PI / z.max(1) as f64;
                // Offset the axis from the cloud centre along the next coordinate direction.
                let off = if z <= 1 {
                    0.0
                } else {
                    radius / half_angle.sin().min(1.0)
                };
                let origin = centre - unit((a + 1) % 3) * off;
                Images::rotational(z, unit(a), origin).map_err(|e| e.to_string())?
            }
            ["mirror", a] => {
                let a = axis_of(Some(a))?;
                Images::mirror(unit(a), lo).map_err(|e| e.to_string())?
            }
            ["lattice", a, c] => {
                let a = axis_of(Some(a))?;
                let c: usize = c.parse().map_err(|_| format!("bad count in '{part}'"))?;
                let length = (hi[a] - lo[a]).max(radius * 1e-12);
                Images::lattice(&[unit(a) * length], &[c]).map_err(|e| e.to_string())?
            }
            _ => {
                return Err(format!(
                    "unknown image spec '{part}': expected rot:Z[:axis], mirror:axis, lattice:axis:count"
                ));
            }
        };
        out = out.combine(&im);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn median_of_odd_even_and_empty() {
        // The middle value, or the mean of two small integers: exact up to round-off.
        assert!((median(&[3.0, 1.0, 2.0]) - 2.0).abs() < 1e-15);
        assert!((median(&[4.0, 1.0]) - 2.5).abs() < 1e-15);
        assert!(median(&[]).is_nan());
    }
}
