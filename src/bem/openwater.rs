//! A propeller in open water by the panel method alone (the paper's BEM baseline; DESIGN §5.2):
//! one blade's panels with the other Z − 1 blades as rotational images, in the blade-fixed frame
//! where the inflow is V_in(x) = V_A e_x − Ω × x (Ω = 2πn e_x), with a helical trailing wake
//! whose pitch is aligned with the computed flow in a few fixed-point iterations.
//!
//! * **Wake.** From each trailing-edge point (the camber line's end at each radial mesh line) a
//!   helix against the rotation: θ = −kΔθ, x = x_TE + P_w kΔθ/2π, `revolutions` turns of
//!   `steps_per_revolution` panels, each strip carrying μ_back − μ_face of its trailing-edge panels
//!   (Morino's condition). The pitch starts between the undisturbed inflow's V_A/n and the blade's
//!   geometric pitch ([`OpenWater::wake_pitch_blend`]); each (experimental) alignment iteration
//!   evaluates the total velocity (inflow, body and wake, with images) on each strip over the
//!   last three quarters of its first revolution and sets P_w = 2πr ū_x / (−ū_θ), relaxed by ½.
//! * **Loads.** p − p∞ = ½ρ(|V_in|² − |q|²) on each panel (steady Bernoulli in the blade frame),
//!   friction ½ρ C_f |q| q A along the surface velocity with Schlichting's
//!   C_f = (2 log₁₀ Re − 0.65)^(−2.3), Re = |q| s/ν, s the distance along the chord from the leading
//!   edge (the paper prints the formula without the 2, which would make C_f 5.6× larger: the
//!   paper's form is [`Friction::SchlichtingAsPrinted`]). T = −Z F_x, Q = −Z M_x;
//!   K_T = T/(ρn²D⁴), K_Q = Q/(ρn²D⁵), η = J K_T/(2π K_Q).

use std::f64::consts::{PI, TAU};
use std::time::Instant;

use rayon::prelude::{IntoParallelIterator, ParallelIterator};
use vortex_fmm::Images;

use crate::bem::BemError;
use crate::bem::influence::{DEFAULT_FAR, Side, influence};
use crate::bem::solve::{Solution, Wake, solve_in_field, transformed};
use crate::geometry::mesh::{Mesh, Panel, Vec3};
use crate::geometry::propeller::Blade;
use crate::geometry::section::{Section, pchip};

/// The friction model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Friction {
    /// No friction.
    Off,
    /// C_f = (2 log₁₀ Re − 0.65)^(−2.3) (Schlichting's turbulent flat plate).
    #[default]
    Schlichting,
    /// C_f = (log₁₀ Re − 0.65)^(−2.3), as printed in the paper's eq. 1.
    SchlichtingAsPrinted,
}

impl Friction {
    /// C_f at Reynolds number `re` (0 below Re = 10: no boundary layer to speak of).
    pub fn cf(self, re: f64) -> f64 {
        if !(re > 10.0) {
            return 0.0;
        }
        match self {
            Friction::Off => 0.0,
            Friction::Schlichting => (2.0 * re.log10() - 0.65).powf(-2.3),
            Friction::SchlichtingAsPrinted => (re.log10() - 0.65).powf(-2.3),
        }
    }
}

/// The operating point and the numerical settings of an open-water computation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpenWater {
    /// Advance ratio J = V_A/(nD).
    pub j: f64,
    /// Rotation rate n (1/s).
    pub n_rps: f64,
    /// Number of blades Z.
    pub blades: usize,
    /// Water density ρ (kg/m³).
    pub rho: f64,
    /// Kinematic viscosity ν (m²/s).
    pub nu: f64,
    /// Friction model.
    pub friction: Friction,
    /// Wake length in revolutions.
    pub revolutions: f64,
    /// Wake panels per revolution.
    pub steps_per_revolution: usize,
    /// The wake's initial pitch at radius r: (1 − b) V_A/n + b P(r), the undisturbed inflow's
    /// helix (b = 0) to the blade's geometric pitch (b = 1).
    pub wake_pitch_blend: f64,
    /// Wake-alignment iterations (0: the initial pitch is kept). **Experimental**: as measured on
    /// the PPTC (validation/README.md) the iteration does not converge at J ≤ 1.2, so the
    /// default is 0.
    pub align_iterations: usize,
}

impl Default for OpenWater {
    fn default() -> Self {
        Self {
            j: 1.0,
            n_rps: 15.0,
            blades: 5,
            rho: 998.0,
            nu: 1.0e-6,
            friction: Friction::Schlichting,
            revolutions: 3.0,
            steps_per_revolution: 30,
            wake_pitch_blend: 0.5,
            align_iterations: 0,
        }
    }
}

/// The result of an open-water computation.
#[derive(Clone, Debug)]
pub struct OpenWaterResult {
    /// Thrust coefficient (pressure and friction).
    pub kt: f64,
    /// Torque coefficient (pressure and friction).
    pub kq: f64,
    /// Open-water efficiency.
    pub eta: f64,
    /// The pressure parts of K_T and K_Q.
    pub kt_pressure: f64,
    /// See `kt_pressure`.
    pub kq_pressure: f64,
    /// Wake pitch at each trailing-edge point after alignment (m).
    pub wake_pitch: Vec<f64>,
    /// K_T after each solve (the alignment history).
    pub kt_history: Vec<f64>,
    /// Body panels of one blade.
    pub n_panels: usize,
    /// Wake panels of one blade.
    pub n_wake_panels: usize,
    /// Wall time (s).
    pub t_s: f64,
}

/// Solves the open-water flow of `blade` meshed with `n_half` × `n_radial` panels.
///
/// # Errors
/// [`BemError`] from the solver; [`BemError::NonFinite`] for a non-physical operating point.
pub fn open_water<S: Section>(
    blade: &Blade<'_, S>,
    n_half: usize,
    n_radial: usize,
    ow: &OpenWater,
) -> Result<OpenWaterResult, BemError> {
    let start = Instant::now();
    for (what, v) in [
        ("advance ratio J", ow.j),
        ("rotation rate n", ow.n_rps),
        ("density", ow.rho),
        ("viscosity", ow.nu),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(BemError::NonFinite { what, value: v });
        }
    }
    let settings = [
        (
            "chordwise panels per side (n_half)",
            n_half as f64,
            2.0,
            "at least 2 (30 in the paper)",
        ),
        (
            "radial panels (n_radial)",
            n_radial as f64,
            1.0,
            "at least 1 (25 in the paper)",
        ),
        (
            "wake revolutions",
            ow.revolutions,
            0.05,
            "a positive wake length, typically 2 to 5 turns",
        ),
        (
            "wake panels per revolution",
            ow.steps_per_revolution as f64,
            4.0,
            "at least 4, typically 20 to 40",
        ),
        ("number of blades", ow.blades as f64, 1.0, "at least 1"),
    ];
    for (what, value, least, hint) in settings {
        if !(value >= least) {
            return Err(BemError::InvalidSetting { what, value, hint });
        }
    }
    if !(0.0..=1.0).contains(&ow.wake_pitch_blend) {
        return Err(BemError::InvalidSetting {
            what: "wake pitch blend",
            value: ow.wake_pitch_blend,
            hint: "between 0 (the inflow's V_A/n) and 1 (the geometric pitch)",
        });
    }
    let diameter = 2.0 * blade.table.radius;
    let omega = TAU * ow.n_rps;
    let v_a = ow.j * ow.n_rps * diameter;
    let inflow = move |x: Vec3| Vec3::new(v_a, omega * x.z, -omega * x.y);
    let images = Images::rotational(ow.blades, Vec3::x(), Vec3::zeros()).map_err(|_| BemError::NonFinite {
        what: "number of blades",
        value: ow.blades as f64,
    })?;
    let mesh = blade.mesh(n_half, n_radial);
    let nc = 2 * n_half;
    // Trailing-edge points: radial mesh lines (the same radii as the mesh).
    let radii: Vec<f64> = (0..=n_radial)
        .map(|j| {
            let (r_h, r_t) = (blade.table.r_r[0], blade.tip);
            r_h + (r_t - r_h) * (0.5 * PI * j as f64 / n_radial as f64).sin()
        })
        .collect();
    let te: Vec<Vec3> = radii.iter().map(|&r| blade.surface_point(r, 1.0, 0.0, 1.0)).collect();
    let panel = |i: usize, j: usize| mesh.panel_at(i as isize, j as isize);
    let back: Vec<usize> = (1..=n_radial).map(|j| panel(nc - 1, j).expect("blade panel")).collect();
    let face: Vec<usize> = (1..=n_radial).map(|j| panel(0, j).expect("blade panel")).collect();
    let blend = ow.wake_pitch_blend;
    let mut pitch: Vec<f64> = radii
        .iter()
        .map(|&r| (1.0 - blend) * v_a / ow.n_rps + blend * pchip(&blade.table.r_r, &blade.table.pitch, r))
        .collect();
    let steps = ((ow.revolutions * ow.steps_per_revolution as f64).ceil() as usize).max(1);
    let dtheta = TAU / ow.steps_per_revolution as f64;
    let reference = omega * blade.table.radius;
    let mut kt_history = Vec::new();
    let mut solution;
    let mut wake;
    let mut iteration = 0;
    loop {
        wake = helical_wake(&mesh, &te, &pitch, steps, dtheta, &back, &face)?;
        solution = solve_in_field(&mesh, Some(&wake), &images, &inflow, reference)?;
        let (kt, _, _, _) = loads(blade, &mesh, &solution, &inflow, ow, n_half, &radii);
        kt_history.push(kt);
        if iteration >= ow.align_iterations {
            break;
        }
        iteration += 1;
        // Align: the mean flow over the first revolution of each strip, sampled between its two
        // helices (on the sheet, away from the trailing vortex lines), mapped back to the lines.
        let samples: Vec<(usize, Vec3)> = (0..te.len() - 1)
            .flat_map(|s| {
                let a = helix_points(te[s], pitch[s], ow.steps_per_revolution, dtheta);
                let b = helix_points(te[s + 1], pitch[s + 1], ow.steps_per_revolution, dtheta);
                let first = (a.len() / 4).max(2);
                (first..a.len())
                    .step_by(2)
                    .map(move |k| (s, (a[k] + b[k] + a[k - 1] + b[k - 1]) * 0.25))
                    .collect::<Vec<_>>()
            })
            .collect();
        let field = InducedField::new(&mesh, &solution, &wake, &images);
        let velocities: Vec<Vec3> = samples
            .clone()
            .into_par_iter()
            .map(|(_, x)| inflow(x) + field.velocity(x))
            .collect();
        let strips = te.len() - 1;
        let (mut sum_x, mut sum_t, mut sum_r) = (vec![0.0; strips], vec![0.0; strips], vec![0.0; strips]);
        for ((s, x), u) in samples.iter().zip(&velocities) {
            let r = x.y.hypot(x.z);
            let e_theta = Vec3::new(0.0, -x.z, x.y) / r;
            sum_x[*s] += u.x;
            sum_t[*s] += -u.dot(&e_theta);
            sum_r[*s] += r;
        }
        let n_per = samples.iter().filter(|(s, _)| *s == 0).count().max(1) as f64;
        let strip_pitch: Vec<Option<f64>> = (0..strips)
            .map(|s| (sum_t[s] > 0.0 && sum_x[s] > 0.0).then(|| TAU * (sum_r[s] / n_per) * sum_x[s] / sum_t[s]))
            .collect();
        for line in 0..te.len() {
            let neighbours: Vec<f64> = [line.checked_sub(1), (line < strips).then_some(line)]
                .into_iter()
                .flatten()
                .filter_map(|s| strip_pitch[s])
                .collect();
            if !neighbours.is_empty() {
                let measured = neighbours.iter().sum::<f64>() / neighbours.len() as f64;
                pitch[line] = 0.5 * (pitch[line] + measured);
            }
        }
    }
    let (kt, kq, kt_p, kq_p) = loads(blade, &mesh, &solution, &inflow, ow, n_half, &radii);
    Ok(OpenWaterResult {
        kt,
        kq,
        eta: ow.j * kt / (TAU * kq),
        kt_pressure: kt_p,
        kq_pressure: kq_p,
        wake_pitch: pitch,
        kt_history,
        n_panels: mesh.len(),
        n_wake_panels: wake.panels.len(),
        t_s: start.elapsed().as_secs_f64(),
    })
}

/// Points of the helix from `p0` of pitch `pitch`, against the rotation, `n` steps of `dtheta`.
fn helix_points(p0: Vec3, pitch: f64, n: usize, dtheta: f64) -> Vec<Vec3> {
    let (r, theta0) = (p0.y.hypot(p0.z), p0.z.atan2(p0.y));
    (0..=n)
        .map(|k| {
            let a = k as f64 * dtheta;
            let theta = theta0 - a;
            Vec3::new(p0.x + pitch * a / TAU, r * theta.cos(), r * theta.sin())
        })
        .collect()
}

fn helical_wake(
    mesh: &Mesh,
    te: &[Vec3],
    pitch: &[f64],
    steps: usize,
    dtheta: f64,
    back: &[usize],
    face: &[usize],
) -> Result<Wake, BemError> {
    let lines: Vec<Vec<Vec3>> = te
        .iter()
        .zip(pitch)
        .map(|(p, &pw)| helix_points(*p, pw, steps, dtheta))
        .collect();
    let mut corners = Vec::new();
    let (mut upper, mut lower) = (Vec::new(), Vec::new());
    for s in 0..te.len() - 1 {
        for k in 0..steps {
            corners.push([lines[s][k], lines[s + 1][k], lines[s + 1][k + 1], lines[s][k + 1]]);
            upper.push(back[s]);
            lower.push(face[s]);
        }
    }
    Wake::from_corners(mesh, &corners, &upper, &lower)
}

/// The perturbation velocity field of a solved body, its wake and their images: every panel
/// copy and its strengths, transformed once, for evaluation at many points.
pub struct InducedField {
    /// (panel copy, source σ, doublet μ).
    elements: Vec<(Panel, f64, f64)>,
}

impl InducedField {
    /// The field of `sol` on `mesh` with `wake`, all copied by `images`.
    pub fn new(mesh: &Mesh, sol: &Solution, wake: &Wake, images: &Images) -> Self {
        let mut elements = Vec::with_capacity(images.len() * (mesh.len() + wake.panels.len()));
        for t in images.transforms() {
            elements.extend(
                mesh.panels
                    .iter()
                    .enumerate()
                    .map(|(k, p)| (transformed(p, t), sol.sigma[k], sol.mu[k])),
            );
            elements.extend(
                wake.panels
                    .iter()
                    .enumerate()
                    .map(|(w, p)| (transformed(p, t), 0.0, sol.wake_mu[w])),
            );
        }
        Self { elements }
    }

    /// The perturbation velocity at `x`.
    pub fn velocity(&self, x: Vec3) -> Vec3 {
        self.elements
            .iter()
            .map(|(p, sigma, mu)| {
                let f = influence(p, x, Side::Outer, DEFAULT_FAR);
                f.source_u * *sigma + f.doublet_u * *mu
            })
            .sum()
    }
}

/// (K_T, K_Q, K_T pressure, K_Q pressure) of the whole propeller from one blade's solution.
fn loads<S: Section>(
    blade: &Blade<'_, S>,
    mesh: &Mesh,
    sol: &Solution,
    inflow: &dyn Fn(Vec3) -> Vec3,
    ow: &OpenWater,
    n_half: usize,
    radii: &[f64],
) -> (f64, f64, f64, f64) {
    let nc = 2 * n_half;
    let n_radial = radii.len() - 1;
    let xc_of = |i: usize| -> f64 {
        if i <= n_half {
            0.5 * (1.0 + (PI * i as f64 / n_half as f64).cos())
        } else {
            0.5 * (1.0 - (PI * (i - n_half) as f64 / n_half as f64).cos())
        }
    };
    let (mut f_p, mut m_p, mut f_f, mut m_f) = (Vec3::zeros(), 0.0, Vec3::zeros(), 0.0);
    for (k, p) in mesh.panels.iter().enumerate() {
        let q = sol.velocity[k];
        let vin = inflow(p.centroid);
        let dp = 0.5 * ow.rho * (vin.norm_squared() - q.norm_squared());
        let force = -p.normal * (dp * p.area);
        f_p += force;
        m_p += p.centroid.cross(&force).x;
        let (i, j) = mesh.grid[k];
        if (1..=n_radial).contains(&j) && i < nc {
            let r_mid = 0.5 * (radii[j - 1] + radii[j]);
            let chord = blade.surface_point(r_mid, 0.0, 0.0, 1.0) - blade.surface_point(r_mid, 1.0, 0.0, 1.0);
            let s = chord.norm() * 0.5 * (xc_of(i) + xc_of(i + 1));
            let speed = q.norm();
            let cf = ow.friction.cf(speed * s / ow.nu);
            let friction = q * (0.5 * ow.rho * cf * speed * p.area);
            f_f += friction;
            m_f += p.centroid.cross(&friction).x;
        }
    }
    let z = ow.blades as f64;
    let d = 2.0 * blade.table.radius;
    let n2 = ow.n_rps * ow.n_rps;
    let kt_of = |fx: f64| -z * fx / (ow.rho * n2 * d.powi(4));
    let kq_of = |mx: f64| -z * mx / (ow.rho * n2 * d.powi(5));
    (kt_of(f_p.x + f_f.x), kq_of(m_p + m_f), kt_of(f_p.x), kq_of(m_p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pptc_open_water_trends_on_a_coarse_mesh() {
        use crate::geometry::propeller::{BladeTable, RakeSign};
        use crate::geometry::section::Naca66a08;
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data/pptc_vp1304_geometry.csv");
        let table = BladeTable::load(&path, 0.125).unwrap();
        let blade = Blade {
            table: &table,
            section: &Naca66a08,
            rake_sign: RakeSign::PffDownstream,
            tip: 0.99,
        };
        let at = |j: f64| {
            open_water(
                &blade,
                8,
                8,
                &OpenWater {
                    j,
                    revolutions: 2.0,
                    steps_per_revolution: 20,
                    ..OpenWater::default()
                },
            )
            .unwrap()
        };
        let (low, high) = (at(0.8), at(1.2));
        // Thrust and torque fall with the advance ratio, stay positive below J ≈ 1.6 (the
        // experiment's zero-thrust point), and the efficiency lies in (0, 1).
        assert!(low.kt > high.kt && high.kt > 0.0, "{} {}", low.kt, high.kt);
        assert!(low.kq > high.kq && high.kq > 0.0);
        assert!(low.eta > 0.0 && low.eta < 1.0 && high.eta > low.eta);
        // Friction lowers thrust and raises torque.
        assert!(low.kt < low.kt_pressure && low.kq > low.kq_pressure);
        // Bad operating points are reported.
        assert!(
            open_water(
                &blade,
                8,
                8,
                &OpenWater {
                    j: f64::NAN,
                    ..OpenWater::default()
                }
            )
            .is_err()
        );
    }

    #[test]
    fn schlichting_friction_coefficient() {
        // At Re = 1e6: (2·6 − 0.65)^(−2.3) = 3.7e-3 (a turbulent flat plate); the printed form
        // (6 − 0.65)^(−2.3) is 5.6× larger.
        let cf = Friction::Schlichting.cf(1e6);
        assert!((cf - 11.35f64.powf(-2.3)).abs() < 1e-15 && cf > 3e-3 && cf < 4.5e-3);
        let printed = Friction::SchlichtingAsPrinted.cf(1e6);
        assert!((printed / cf - 5.6).abs() < 0.2, "{}", printed / cf);
        assert!(Friction::Off.cf(1e6) == 0.0); // exactly: the model is off
    }
}
