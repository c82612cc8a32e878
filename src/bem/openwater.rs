//! A propeller in open water by the panel method alone (the paper's BEM baseline; DESIGN §5.2):
//! one blade's panels with the other Z − 1 blades as rotational images, in the blade-fixed frame
//! where the inflow is V_in(x) = V_A e_x − Ω × x (Ω = 2πn e_x), with a helical trailing wake
//! whose pitch is aligned with the computed flow in a few fixed-point iterations.
//!
//! * **Wake.** From each trailing-edge point (the camber line's end at each radial mesh line) a
//!   helix against the rotation: θ = −θ_k, x = x_TE + P_w θ_k/2π, `revolutions` turns in steps
//!   that grow from a small first one ([`OpenWater::wake_first_step`]) to Δθ = 2π /
//!   `steps_per_revolution`, each strip carrying μ_back − μ_face of its trailing-edge panels
//!   (Morino's condition). The pitch starts between the undisturbed inflow's V_A/n and the blade's
//!   geometric pitch ([`OpenWater::wake_pitch_blend`]); each alignment iteration evaluates the
//!   total velocity (inflow, body and wake, with images; the wake's vortex lines desingularised)
//!   averaged around the circumference at stations along each line's first revolution, takes
//!   the pitch a particle of that mean flow follows, 2πr⟨ū_x/ū_t⟩ (`align`), a quadratic fit in
//!   r over the lines, and relaxes the pitch by ½ toward it (a force-free wake in the axial
//!   direction, radii kept: no contraction).
//! * **Loads.** p − p∞ = ½ρ(|V_in|² − |q|²) on each panel (steady Bernoulli in the blade frame),
//!   friction ½ρ C_f |q| q A along the surface velocity with Schlichting's
//!   C_f = (2 log₁₀ Re − 0.65)^(−2.3), Re = |q| s/ν, s the distance along the chord from the leading
//!   edge (the paper prints the formula without the 2, which would make C_f 5.6× larger: the
//!   paper's form is [`Friction::SchlichtingAsPrinted`]; a laminar-then-turbulent line is
//!   [`Friction::Transitional`]). T = −Z F_x, Q = −Z M_x;
//!   K_T = T/(ρn²D⁴), K_Q = Q/(ρn²D⁵), η = J K_T/(2π K_Q).

use std::f64::consts::{PI, TAU};
use std::time::Instant;

use rayon::prelude::{IntoParallelIterator, ParallelIterator};
use vortex_fmm::Images;

use crate::bem::BemError;
use crate::bem::influence::{DEFAULT_FAR, Side, influence};
use crate::bem::solve::{Kutta, Matrices, Solution, Wake, assemble, reassemble, solve_in_field_assembled, transformed};
use crate::geometry::hub::Hub;
use crate::geometry::mesh::{Mesh, Panel, Vec3};
use crate::geometry::propeller::Blade;
use crate::geometry::section::{Section, pchip};

/// The friction model: the local skin-friction coefficient c_f(Re_x) of a flat plate, Re_x =
/// |q| s/ν with s the distance along the chord from the leading edge (DESIGN §5.2 exposes it as a
/// model choice).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Friction {
    /// No friction.
    Off,
    /// C_f = (2 log₁₀ Re − 0.65)^(−2.3) (Schlichting's turbulent flat plate).
    #[default]
    Schlichting,
    /// C_f = (log₁₀ Re − 0.65)^(−2.3), as printed in the paper's eq. 1.
    SchlichtingAsPrinted,
    /// A laminar leading part and a turbulent rest: Blasius' c_f = 0.664/√Re_x up to
    /// `re_transition`, then [`Friction::Schlichting`] from a virtual origin that keeps the
    /// momentum thickness continuous at the transition (Schlichting, *Boundary-Layer Theory*,
    /// ch. 21: a turbulent plate has θ/x = C_F/2 with C_F = 0.455/(log₁₀ Re)^2.58, the laminar one
    /// θ = 0.664 x/√Re_x). A flat plate in a quiet stream transitions near Re_x = 5e5; a model
    /// propeller at Re(0.7R) ≈ 9e5 (the PPTC) is in that range, where the fully turbulent line
    /// overestimates the friction.
    Transitional {
        /// Re_x at the transition (> 0).
        re_transition: f64,
    },
}

impl Friction {
    /// C_f at Reynolds number `re` (0 below Re = 10: no boundary layer to speak of).
    pub fn cf(self, re: f64) -> f64 {
        if !(re > 10.0) {
            return 0.0;
        }
        match self {
            Friction::Off => 0.0,
            Friction::Schlichting => turbulent_cf(re),
            Friction::SchlichtingAsPrinted => (re.log10() - 0.65).powf(-2.3),
            Friction::Transitional { re_transition } => {
                if re < re_transition {
                    0.664 / re.sqrt()
                } else {
                    turbulent_cf(re - re_transition + virtual_origin_re(re_transition))
                }
            }
        }
    }
}

/// Schlichting's local turbulent c_f = (2 log₁₀ Re_x − 0.65)^(−2.3).
fn turbulent_cf(re: f64) -> f64 {
    (2.0 * re.log10() - 0.65).powf(-2.3)
}

/// The Reynolds number Re_e of a turbulent plate, measured from its own (virtual) origin, whose
/// momentum-thickness Reynolds number Re_e C_F(Re_e)/2, C_F = 0.455/(log₁₀ Re_e)^2.58, equals the
/// laminar 0.664 √Re_tr at the transition. Re_θ grows monotonically with Re_e, so bisection in
/// log Re_e between 10 and Re_tr (a turbulent layer is thicker at equal length) finds it.
fn virtual_origin_re(re_transition: f64) -> f64 {
    let target = 0.664 * re_transition.sqrt();
    let re_theta = |re: f64| 0.5 * re * 0.455 / re.log10().powf(2.58);
    let (mut lo, mut hi) = (10f64.ln(), re_transition.max(20.0).ln());
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if re_theta(mid.exp()) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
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
    /// Wake panels per revolution (the full step Δθ = 2π/`steps_per_revolution`).
    pub steps_per_revolution: usize,
    /// The first wake step as a fraction of Δθ; the steps grow by 1.3 per panel up to Δθ. A
    /// first panel as long as the trailing-edge panels are wide keeps the wake's near field
    /// resolved where the Kutta condition is applied: K_T at J = 1.0 on the 60 × 25 PPTC mesh
    /// moves by 3 % from 1 to 0.1 and by 0.2 % from 0.1 to 0.03 (validation/README.md).
    pub wake_first_step: f64,
    /// The wake's initial pitch at radius r: (1 − b) V_A/n + b P(r), the undisturbed inflow's
    /// helix (b = 0) to the blade's geometric pitch (b = 1).
    pub wake_pitch_blend: f64,
    /// The Kutta condition (Morino's linear one, or the iterative pressure condition).
    pub kutta: Kutta,
    /// Wake-alignment iterations (0: the initial pitch is kept). On the PPTC at 60 × 25, K_T
    /// changes by less than 0.1 % after the fourth (validation/README.md).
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
            wake_first_step: 0.1,
            wake_pitch_blend: 0.5,
            align_iterations: 4,
            kutta: Kutta::Linear,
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
    /// Open-water efficiency η = J K_T/(2π K_Q); None where K_T ≤ 0 or K_Q ≤ 0 (a propeller
    /// that gives no thrust, or takes no torque, has no efficiency: the ratio of two negative
    /// coefficients is not one).
    pub eta: Option<f64>,
    /// The pressure parts of K_T and K_Q.
    pub kt_pressure: f64,
    /// See `kt_pressure`.
    pub kq_pressure: f64,
    /// Wake pitch of the line from each trailing-edge point after alignment (m).
    pub wake_pitch: Vec<f64>,
    /// K_T after each solve (the alignment history).
    pub kt_history: Vec<f64>,
    /// Wall time of each iteration (wake, solve, loads and, but for the last, the alignment; s).
    pub iteration_s: Vec<f64>,
    /// Body panels of one blade.
    pub n_panels: usize,
    /// Hub panels of one blade's sector (0 without a hub).
    pub n_hub_panels: usize,
    /// Wake panels of one blade.
    pub n_wake_panels: usize,
    /// Wall time (s).
    pub t_s: f64,
    /// The body's mesh: the blade's panels (`n_panels`), then the hub's.
    pub mesh: Mesh,
    /// Doublet strength μ (perturbation potential, m²/s) on each panel.
    pub mu: Vec<f64>,
    /// Pressure coefficient K_p = (p − p∞)/(ρn²D²) on each panel.
    pub kp: Vec<f64>,
    /// Circulation Γ (m²/s) of each radial strip (its trailing-edge μ jump), root to tip, with the
    /// strips' mid radii r/R in `strip_r_r`.
    pub circulation: Vec<f64>,
    /// See `circulation`.
    pub strip_r_r: Vec<f64>,
}

/// Solves the open-water flow of `blade` meshed with `n_half` × `n_radial` panels, without a hub.
///
/// # Errors
/// [`BemError`] from the solver; [`BemError::NonFinite`] for a non-physical operating point.
pub fn open_water<S: Section>(
    blade: &Blade<'_, S>,
    n_half: usize,
    n_radial: usize,
    ow: &OpenWater,
) -> Result<OpenWaterResult, BemError> {
    open_water_with_hub(blade, n_half, n_radial, ow, None)
}

/// [`open_water`] with an optional `hub` (the blade's root cap left out, its root section on the
/// hub; the hub's forces are not part of K_T and K_Q, which are the blades' as in the
/// experiment's blades-only table).
///
/// # Errors
/// As [`open_water`].
pub fn open_water_with_hub<S: Section>(
    blade: &Blade<'_, S>,
    n_half: usize,
    n_radial: usize,
    ow: &OpenWater,
    hub: Option<&Hub>,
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
            MIN_RADIAL_PANELS as f64,
            "at least 2: one strip gives K_T of the wrong sign (25 in the paper)",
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
    if !(ow.j <= MAX_ADVANCE_RATIO) {
        return Err(BemError::InvalidSetting {
            what: "advance ratio J",
            value: ow.j,
            hint: "J in (0, 5] (MAX_ADVANCE_RATIO): beyond it the inflow's helix is nearly axial and no \
                   propeller gives thrust",
        });
    }
    if !(ow.wake_first_step > 0.0 && ow.wake_first_step <= 1.0) {
        return Err(BemError::InvalidSetting {
            what: "first wake step",
            value: ow.wake_first_step,
            hint: "a fraction of the wake step in (0, 1], typically 0.1",
        });
    }
    if !(0.0..=1.0).contains(&ow.wake_pitch_blend) {
        return Err(BemError::InvalidSetting {
            what: "wake pitch blend",
            value: ow.wake_pitch_blend,
            hint: "between 0 (the inflow's V_A/n) and 1 (the geometric pitch)",
        });
    }
    let size = footprint(n_half, n_radial, ow, hub);
    if !(size.bytes <= MEMORY_BUDGET_BYTES) {
        return Err(BemError::TooLarge {
            gigabytes: size.bytes * 1e-9,
            n_body: size.n_body,
            n_wake: size.n_wake,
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
    let blade_mesh = blade.mesh_with_root_cap(n_half, n_radial, hub.is_none());
    let n_blade = blade_mesh.len();
    let root_ring = blade.section_ring(blade.table.r_r[0], n_half);
    let nc = 2 * n_half;
    // Trailing-edge points: radial mesh lines (the same radii as the mesh).
    let radii: Vec<f64> = (0..=n_radial)
        .map(|j| {
            let (r_h, r_t) = (blade.table.r_r[0], blade.tip);
            r_h + (r_t - r_h) * (0.5 * PI * j as f64 / n_radial as f64).sin()
        })
        .collect();
    let te: Vec<Vec3> = radii.iter().map(|&r| blade.surface_point(r, 1.0, 0.0, 1.0)).collect();
    // A trailing-edge panel of zero area (from_grid leaves it out) is a blade too small or too
    // large for double precision: its lengths' squares under- or overflow.
    let panel = |i: usize, j: usize| {
        blade_mesh
            .panel_at(i as isize, j as isize)
            .ok_or(BemError::DegenerateBlade { strip: j - 1 })
    };
    let back: Vec<usize> = (1..=n_radial).map(|j| panel(nc - 1, j)).collect::<Result<_, _>>()?;
    let face: Vec<usize> = (1..=n_radial).map(|j| panel(0, j)).collect::<Result<_, _>>()?;
    let blend = ow.wake_pitch_blend;
    let mut pitch: Vec<f64> = radii
        .iter()
        .map(|&r| (1.0 - blend) * v_a / ow.n_rps + blend * pchip(&blade.table.r_r, &blade.table.pitch, r))
        .collect();
    let dtheta = TAU / ow.steps_per_revolution as f64;
    let angles = wake_angles(TAU * ow.revolutions, dtheta, ow.wake_first_step * dtheta);
    let reference = omega * blade.table.radius;
    let mut kt_history = Vec::new();
    // The body: the blade, and the hub's sector whose aft block follows the wake's root line.
    let body = |root_pitch: f64| match hub {
        None => blade_mesh.clone(),
        Some(h) => Mesh::join(&[
            blade_mesh.clone(),
            h.sector_mesh(&root_ring, ow.blades, root_pitch, &angles),
        ]),
    };
    // The body's matrices of the previous iteration: without a hub the body does not change
    // between alignment iterations, and with one only the hub's aft block (which follows the
    // wake's root line) moves, so only its rows and columns are computed again.
    let mut body_matrices: Option<(Mesh, Matrices)> = None;
    let mut solution;
    let mut wake;
    let mut mesh;
    let mut iteration = 0;
    let mut iteration_s = Vec::new();
    loop {
        let t_iteration = Instant::now();
        mesh = body(pitch[0]);
        wake = helical_wake(&mesh, &te, &pitch, &angles, &back, &face)?;
        let matrices = match &body_matrices {
            None => assemble(&mesh, &images, DEFAULT_FAR),
            Some((previous, m)) => reassemble(m, previous, &mesh, &images, DEFAULT_FAR),
        };
        solution = solve_in_field_assembled(
            &mesh,
            Some(&wake),
            &images,
            &inflow,
            reference,
            ow.kutta,
            Some(&matrices),
        )?;
        body_matrices = Some((mesh.clone(), matrices));
        let (kt, _, _, _) = loads(blade, &mesh, n_blade, &solution, &inflow, ow, n_half, &radii);
        kt_history.push(kt);
        if iteration >= ow.align_iterations {
            iteration_s.push(t_iteration.elapsed().as_secs_f64());
            break;
        }
        iteration += 1;
        let field = InducedField::new(&mesh, &solution, &wake, &images);
        align(&mut pitch, &te, ow.blades, hub.is_some(), &|x: Vec3, core: f64| {
            inflow(x) + field.velocity_with_core(x, core)
        });
        iteration_s.push(t_iteration.elapsed().as_secs_f64());
    }
    let (kt, kq, kt_p, kq_p) = loads(blade, &mesh, n_blade, &solution, &inflow, ow, n_half, &radii);
    let kp: Vec<f64> = mesh
        .panels
        .iter()
        .zip(&solution.velocity)
        .map(|(p, q)| 0.5 * (inflow(p.centroid).norm_squared() - q.norm_squared()) / (ow.n_rps * diameter).powi(2))
        .collect();
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(kt.is_finite() && kq.is_finite() && finite(&kp) && finite(&solution.mu)) {
        return Err(BemError::NonFiniteLoads { kt, kq });
    }
    Ok(OpenWaterResult {
        kt,
        kq,
        eta: (kt > 0.0 && kq > 0.0).then(|| ow.j * kt / (TAU * kq)),
        kt_pressure: kt_p,
        kq_pressure: kq_p,
        wake_pitch: pitch,
        kt_history,
        iteration_s,
        n_panels: n_blade,
        n_hub_panels: mesh.len() - n_blade,
        n_wake_panels: wake.panels.len(),
        t_s: start.elapsed().as_secs_f64(),
        kp,
        circulation: (0..n_radial)
            .map(|s| solution.wake_mu[s * (angles.len() - 1)])
            .collect(),
        strip_r_r: radii.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect(),
        mu: solution.mu,
        mesh,
    })
}

/// The largest advance ratio J = V_A/(nD) accepted. Marine propellers reach zero thrust near
/// J ≈ P/D (the PPTC at J ≈ 1.6; a very coarse pitch P/D ≈ 2 a little beyond), so 5 is generous;
/// beyond it the wake's helices stretch toward straight lines and their panels degenerate.
pub const MAX_ADVANCE_RATIO: f64 = 5.0;

/// The fewest radial panels: one strip gives K_T and K_Q of the wrong sign on the PPTC at every
/// chordwise count measured (validation/README.md, "radial panels").
pub const MIN_RADIAL_PANELS: usize = 2;

/// The radial panels from which K_T stays within 4 % of the 25-panel value on the PPTC at
/// 60 chordwise panels and J = 1 (−0.6, +2.0, +1.4, −3.5, +0.9 % at 9, 10, 11, 12, 16;
/// validation/README.md, "radial panels"); fewer run, with a warning.
pub const RECOMMENDED_RADIAL_PANELS: usize = 9;

/// The memory an open-water computation may take (bytes, estimated by [`footprint`]).
pub const MEMORY_BUDGET_BYTES: f64 = 4e9;

/// The size of an open-water computation (per blade) and its estimated peak memory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    /// Body panels N of one blade (and its hub sector), an upper estimate.
    pub n_body: f64,
    /// Wake panels N_w of one blade.
    pub n_wake: f64,
    /// Estimated peak memory (bytes).
    pub bytes: f64,
}

/// The [`Footprint`] of [`open_water_with_hub`] with these settings, computed without allocating
/// (in floating point, so that absurd counts neither overflow nor abort): 48 N² bytes for the
/// dense body matrices (Φ^D and Φ^S, the assembly's rows, the copy that takes the wake's
/// columns, the LU factor, and the previous iteration's kept for reassembly), 16 N n_radial for
/// the strips' wake potentials and the pressure Kutta condition's responses, and 400 Z (N + N_w)
/// for the panels' image copies (the wake's influence, the induced field of the alignment).
pub fn footprint(n_half: usize, n_radial: usize, ow: &OpenWater, hub: Option<&Hub>) -> Footprint {
    let (n_half, n_radial) = (n_half as f64, n_radial as f64);
    let dtheta = TAU / ow.steps_per_revolution as f64;
    let steps = wake_step_count(TAU * ow.revolutions, dtheta, ow.wake_first_step * dtheta);
    let hub_panels = hub.map_or(0.0, |h| {
        let m = h.circumferential as f64;
        let aft = wake_step_count(TAU * h.aft_revolutions, dtheta, ow.wake_first_step * dtheta).min(steps);
        (m + 2.0 * n_half) * (h.nose.len() as f64 + h.cylinder_panels as f64) + m * n_half + m * (aft + 1.0)
    });
    let n_body = 2.0 * n_half * (n_radial + 2.0) + hub_panels;
    let n_wake = n_radial * steps;
    let bytes = 48.0 * n_body * n_body + 16.0 * n_body * n_radial + 400.0 * ow.blades as f64 * (n_body + n_wake);
    Footprint { n_body, n_wake, bytes }
}

/// The number of steps of [`wake_angles`]`(total, dtheta, first)` (up to a step's rounding),
/// without building them.
fn wake_step_count(total: f64, dtheta: f64, first: f64) -> f64 {
    let (mut angle, mut step, mut count) = (0.0, first.min(dtheta), 0.0);
    if !(step > 0.0) {
        return f64::INFINITY;
    }
    while step < dtheta && angle < total {
        angle += step;
        step *= WAKE_STEP_GROWTH;
        count += 1.0;
    }
    count + ((total - angle) / dtheta).max(0.0).ceil()
}

/// The wake's angles behind the trailing edge: steps growing by [`WAKE_STEP_GROWTH`] from
/// `first` up to `dtheta`, to `total`.
fn wake_angles(total: f64, dtheta: f64, first: f64) -> Vec<f64> {
    let mut angles = vec![0.0];
    let mut step = first.min(dtheta);
    while angles[angles.len() - 1] < total * (1.0 - 1e-12) {
        let last = angles[angles.len() - 1];
        angles.push((last + step).min(total));
        step = (step * WAKE_STEP_GROWTH).min(dtheta);
    }
    angles
}

/// Ratio of consecutive wake steps while they grow from the first to the full step.
const WAKE_STEP_GROWTH: f64 = 1.3;

/// The helix from `p0` of pitch `pitch` at the angles `angles` behind it (against the rotation).
fn helix_at(p0: Vec3, pitch: f64, angles: &[f64]) -> Vec<Vec3> {
    let (r, theta0) = (p0.y.hypot(p0.z), p0.z.atan2(p0.y));
    angles
        .iter()
        .map(|&a| {
            let theta = theta0 - a;
            Vec3::new(p0.x + pitch * a / TAU, r * theta.cos(), r * theta.sin())
        })
        .collect()
}

/// The wake panels between the helices of pitch `pitch[line]` from the trailing-edge points `te`
/// at the angles `angles` (strip s between lines s and s + 1, carrying μ(`back`\[s\]) −
/// μ(`face`\[s\])), panel index s·steps + k.
fn helical_wake(
    mesh: &Mesh,
    te: &[Vec3],
    pitch: &[f64],
    angles: &[f64],
    back: &[usize],
    face: &[usize],
) -> Result<Wake, BemError> {
    let steps = angles.len() - 1;
    let lines: Vec<Vec<Vec3>> = te.iter().zip(pitch).map(|(p, &pw)| helix_at(*p, pw, angles)).collect();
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

/// One wake-alignment step, from the slipstream's circumferential mean flow. Each line's pitch
/// is the one a fluid particle of that mean flow takes over the line's first revolution: along
/// the current helix (radius r, the trailing edge's), dx/dθ = r ū_x/ū_t, so
/// $$P = 2\pi\,\Delta x/\Delta\theta = 2\pi r\,\langle \bar u_x/\bar u_t\rangle_\theta,$$
/// the mean over [`ALIGN_STATIONS`] stations at equal angles over the revolution (u_t = −u·e_θ,
/// the speed against the rotation). The bar is the mean of the flow `velocity(x, core)` at
/// [`ALIGN_MEAN_POINTS`] = M points of the station's x and r, at the angles (j + ½)·2π/(M Z)
/// from it: spread evenly over one blade spacing, none on this blade's sheet, with Z-fold
/// periodicity the mean of 5M points around the circle. The vortex lines get a core of half the
/// local strip width (another blade's sheet may pass near a point). This is the lifting-surface
/// codes' alignment with the circumferentially averaged induced velocities (Greeley & Kerwin
/// 1982, *SNAME Trans.* 90): the flow on the sheet itself, sampled before, is dominated near the
/// trailing edge by the blade's camber and later by the neighbour sheets' lines (measured on the
/// PPTC at J = 1: local pitches from 0 to 7 D along one line; validation/README.md). Then over
/// the lines a quadratic in r fitted by least squares (lines of independent pitch drift into
/// each other: measured, the unsmoothed iteration diverges), relaxed by ½ toward the new pitch.
/// With `root_on_hub` the root line (on the hub's surface) is not sampled.
fn align(
    pitch: &mut [f64],
    te: &[Vec3],
    blades: usize,
    root_on_hub: bool,
    velocity: &(dyn Fn(Vec3, f64) -> Vec3 + Sync),
) {
    let strips = te.len() - 1;
    let (stations, m) = (ALIGN_STATIONS, ALIGN_MEAN_POINTS);
    let measured: Vec<Option<f64>> = (0..te.len())
        .flat_map(|line| (0..stations).map(move |i| (line, i)))
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|(line, i)| {
            if root_on_hub && line == 0 {
                return None;
            }
            let p0 = te[line];
            let (r, theta0) = (p0.y.hypot(p0.z), p0.z.atan2(p0.y));
            let core = 0.5 * (te[line.min(strips - 1) + 1] - te[line.min(strips - 1)]).norm();
            let a = TAU * (i as f64 + 0.5) / stations as f64;
            let x = p0.x + pitch[line] * a / TAU;
            let (mut ux, mut ut) = (0.0, 0.0);
            for j in 0..m {
                let theta = theta0 - a + TAU * (j as f64 + 0.5) / (m * blades) as f64;
                let (sin, cos) = theta.sin_cos();
                let u = velocity(Vec3::new(x, r * cos, r * sin), core);
                ux += u.x;
                ut += u.y * sin - u.z * cos;
            }
            (ux > 0.0 && ut > 0.0).then(|| TAU * r * ux / ut)
        })
        .collect();
    // Per line the mean over the revolution, then a quadratic in r fitted by least squares over
    // the lines (a smooth radial distribution: free lines of independent pitch drift into each
    // other).
    let radius: Vec<f64> = te.iter().map(|p| p.y.hypot(p.z)).collect();
    let (r_lo, r_hi) = (radius[0], radius[radius.len() - 1]);
    let mut normal = [[0.0; 3]; 3];
    let mut rhs = [0.0; 3];
    // A root line on the hub lies on the hub's panels, where their influences are singular: it
    // takes the fitted pitch without a sample of its own.
    for line in usize::from(root_on_hub)..te.len() {
        let values: Vec<f64> = measured[line * stations..(line + 1) * stations]
            .iter()
            .flatten()
            .copied()
            .collect();
        if values.is_empty() {
            continue;
        }
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let t = (radius[line] - r_lo) / (r_hi - r_lo);
        let basis = [1.0, t, t * t];
        for a in 0..3 {
            rhs[a] += basis[a] * mean;
            for b in 0..3 {
                normal[a][b] += basis[a] * basis[b];
            }
        }
    }
    let m = nalgebra::Matrix3::from_fn(|a, b| normal[a][b]);
    let Some(c) = m.lu().solve(&nalgebra::Vector3::from(rhs)) else {
        return;
    };
    for (line, p) in pitch.iter_mut().enumerate() {
        let t = (radius[line] - r_lo) / (r_hi - r_lo);
        let fitted = c[0] + c[1] * t + c[2] * t * t;
        if fitted > 0.0 {
            *p = 0.5 * (*p + fitted);
        }
    }
}

/// Stations per wake line over its first revolution at which [`align`] takes the mean flow (24
/// moved K_T and 10K_Q by ≤ 0.05 % on the PPTC).
const ALIGN_STATIONS: usize = 12;

/// Points over one blade spacing whose mean is the circumferential mean flow of [`align`]. Two
/// (at ¼ and ¾ of the spacing) cancel the blade frequency's first harmonic; on the PPTC, 4 or 8
/// points moved K_T and 10K_Q by ≤ 0.15 % at J = 0.8–1.2, for twice and four times the time
/// of the alignment.
const ALIGN_MEAN_POINTS: usize = 2;

/// The perturbation velocity field of a solved body, its wake and their images: every panel
/// copy and its strengths, transformed once, for evaluation at many points.
pub struct InducedField {
    /// (panel copy, source σ, doublet μ).
    elements: Vec<(Panel, f64, f64)>,
    /// Whether each element is a wake panel.
    is_wake: Vec<bool>,
}

impl InducedField {
    /// The field of `sol` on `mesh` with `wake`, all copied by `images`.
    pub fn new(mesh: &Mesh, sol: &Solution, wake: &Wake, images: &Images) -> Self {
        let mut elements = Vec::with_capacity(images.len() * (mesh.len() + wake.panels.len()));
        let mut is_wake = Vec::with_capacity(elements.capacity());
        for t in images.transforms() {
            is_wake.extend(std::iter::repeat_n(false, mesh.len()));
            is_wake.extend(std::iter::repeat_n(true, wake.panels.len()));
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
        Self { elements, is_wake }
    }

    /// [`InducedField::velocity`] with the wake panels' edges (vortex lines) given a core of
    /// radius `core`: each segment's Biot–Savart velocity times h²/(h² + core²), h the distance
    /// to its line (the usual desingularisation of vortex-lattice wakes), for evaluation on or
    /// near the wake sheet.
    pub fn velocity_with_core(&self, x: Vec3, core: f64) -> Vec3 {
        self.elements
            .iter()
            .zip(&self.is_wake)
            .map(|((p, sigma, mu), &wake)| {
                if wake {
                    ring_velocity(&p.vertices, x, core) * *mu
                } else {
                    let f = influence(p, x, Side::Outer, DEFAULT_FAR);
                    f.source_u * *sigma + f.doublet_u * *mu
                }
            })
            .sum()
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

/// The velocity of a unit doublet panel with corners `vertices` (the vortex ring along its edges,
/// the sign of [`influence`]'s doublet velocity) at `x`, each edge desingularised by a core of
/// radius `core` (see [`InducedField::velocity_with_core`]).
fn ring_velocity(vertices: &[Vec3; 4], x: Vec3, core: f64) -> Vec3 {
    let mut u = Vec3::zeros();
    for k in 0..4 {
        let (q0, q1) = (vertices[k], vertices[(k + 1) % 4]);
        let l2 = (q1 - q0).norm_squared();
        if l2 == 0.0 {
            continue;
        }
        let (r1, r2) = (x - q0, x - q1);
        let (a, b) = (r1.norm(), r2.norm());
        let cross = r1.cross(&r2);
        // (a + b)/(ab(ab + r1·r2)) = (a + b)(ab − r1·r2)/(ab |r1 × r2|²), |r1 × r2|² = l² h².
        let denominator = a * b * (cross.norm_squared() + core * core * l2);
        if denominator > 0.0 {
            u += cross * ((a + b) * (a * b - r1.dot(&r2)) / denominator);
        }
    }
    u * (-0.25 / PI)
}

/// (K_T, K_Q, K_T pressure, K_Q pressure) of the whole propeller from one blade's solution: the
/// first `n_blade` panels of `mesh` (the blade; a hub's panels follow).
#[allow(clippy::too_many_arguments)] // the loads need the blade, its mesh and the operating point
fn loads<S: Section>(
    blade: &Blade<'_, S>,
    mesh: &Mesh,
    n_blade: usize,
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
    for (k, p) in mesh.panels.iter().enumerate().take(n_blade) {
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
    fn a_coarse_radial_mesh_gives_a_thrust_near_the_fine_one() {
        // At 9–11 radial panels the tip strip's trailing-edge panels have nearly parallel grid
        // directions; the surface gradient's 2 × 2 solve amplified its stencil errors there (K_p
        // to −27 000, K_T −2.7 at 60 × 10) until such panels kept the chordwise derivative
        // alone (`MIN_STENCIL_SIN2`). Without alignment, on three wake turns, the 60-chordwise K_T
        // at 9, 10 and 11 strips is now +1.4, +3.1 and +2.2 % from the 25-strip value (measured);
        // 10 % bounds a coarse mesh's discretisation error (the aligned case is within 4 % from 9
        // strips) and catches the broken solve, which was 770 % off.
        use crate::geometry::propeller::test_support::{pptc, pptc_blade};
        let table = pptc();
        let blade = pptc_blade(&table);
        let ow = OpenWater {
            revolutions: 1.0,
            align_iterations: 0,
            ..OpenWater::default()
        };
        let kt = |n_radial: usize| open_water(&blade, 30, n_radial, &ow).unwrap().kt;
        let fine = kt(25);
        for n_radial in [9, 10, 11] {
            let coarse = kt(n_radial);
            assert!(
                (coarse / fine - 1.0).abs() < 0.1,
                "{n_radial} strips: K_T {coarse} against {fine}"
            );
        }
    }

    #[test]
    fn pptc_open_water_trends_on_a_coarse_mesh() {
        use crate::geometry::propeller::test_support::{pptc, pptc_blade};
        let table = pptc();
        let blade = pptc_blade(&table);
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
        let (low_eta, high_eta) = (low.eta.unwrap(), high.eta.unwrap());
        assert!(low_eta > 0.0 && low_eta < 1.0 && high_eta > low_eta);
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

    /// K_T and K_Q from a hand-computable pressure field: one panel facing upstream (normal −x)
    /// with p − p∞ = −P₀ on area A₁, one facing the rotation (normal +e_θ, the side the relative
    /// flow meets) at radius r with p − p∞ = +P₁ on area A₂, friction off. The suction pulls the
    /// first panel upstream, T = Z P₀ A₁; the pressure pushes the second against the rotation,
    /// Q = Z r P₁ A₂; K_T = T/(ρn²D⁴), K_Q = Q/(ρn²D⁵).
    #[test]
    fn thrust_and_torque_coefficients_on_a_hand_computable_case() {
        use crate::geometry::propeller::test_support::{pptc, pptc_blade};
        let table = pptc();
        let blade = pptc_blade(&table);
        let (r, a): (f64, f64) = (0.1, 0.01);
        // Panel 1 in the plane x = 0 around (0, r, 0), normal −x; panel 2 in the plane z = 0
        // around (0.01, r, 0), normal +z (= e_θ on the +y axis).
        let square = |c: Vec3, u: Vec3, v: Vec3| {
            let h = 0.5 * a.sqrt();
            Mesh::from_grid(
                &[
                    vec![c - u * h - v * h, c - u * h + v * h],
                    vec![c + u * h - v * h, c + u * h + v * h],
                ],
                false,
            )
        };
        let mut m1 = square(Vec3::new(0.0, r, 0.0), Vec3::y(), Vec3::z());
        if m1.panels[0].normal.x > 0.0 {
            m1.flip_orientation();
        }
        let mut m2 = square(Vec3::new(0.01, r, 0.0), Vec3::x(), Vec3::y());
        if m2.panels[0].normal.z < 0.0 {
            m2.flip_orientation();
        }
        let mesh = Mesh::join(&[m1, m2]);
        let ow = OpenWater {
            j: 0.8,
            friction: Friction::Off,
            ..OpenWater::default()
        };
        let (d, omega) = (0.25, TAU * ow.n_rps);
        let v_a = ow.j * ow.n_rps * d;
        let inflow = move |x: Vec3| Vec3::new(v_a, omega * x.z, -omega * x.y);
        let (p0, p1) = (2000.0, 500.0);
        // |q|² = |V_in|² − 2(p − p∞)/ρ.
        let velocity: Vec<Vec3> = mesh
            .panels
            .iter()
            .zip([-p0, p1])
            .map(|(p, dp)| {
                let vin = inflow(p.centroid);
                vin.normalize() * (vin.norm_squared() - 2.0 * dp / ow.rho).sqrt()
            })
            .collect();
        let sol = Solution {
            mu: vec![0.0; 2],
            sigma: vec![0.0; 2],
            velocity,
            cp: vec![0.0; 2],
            wake_mu: vec![],
        };
        let (kt, kq, kt_p, kq_p) = loads(&blade, &mesh, 2, &sol, &inflow, &ow, 1, &[0.3, 0.99]);
        let z = ow.blades as f64;
        let n2 = ow.n_rps * ow.n_rps;
        let kt_hand = z * p0 * a / (ow.rho * n2 * d.powi(4));
        let kq_hand = z * r * p1 * a / (ow.rho * n2 * d.powi(5));
        // Exact up to rounding: the two panels are flat squares and the sums have two terms.
        assert!((kt - kt_hand).abs() < 1e-12 * kt_hand, "{kt} {kt_hand}");
        assert!((kq - kq_hand).abs() < 1e-12 * kq_hand, "{kq} {kq_hand}");
        // Friction is off: the totals are the pressure parts (to rounding: both sums are the same).
        assert!((kt - kt_p).abs() < 1e-15 && (kq - kq_p).abs() < 1e-15);
    }

    /// Audit finding 1: a diameter of 1e20 (or 1e-100) panicked at the `expect("blade panel")`
    /// of a trailing-edge panel that had fallen out of the mesh. Sizes whose panel areas under-
    /// or overflow are errors.
    #[test]
    fn blades_beyond_double_precision_are_errors_not_panics() {
        use crate::geometry::propeller::BladeTable;
        use crate::geometry::propeller::test_support::pptc_blade;
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data/pptc_vp1304_geometry.csv");
        for radius in [1e-200, 1e200] {
            let table = BladeTable::load(&path, radius).unwrap();
            let ow = OpenWater {
                revolutions: 0.5,
                steps_per_revolution: 8,
                align_iterations: 0,
                ..OpenWater::default()
            };
            let err = open_water(&pptc_blade(&table), 4, 4, &ow).unwrap_err();
            assert!(
                matches!(
                    err,
                    BemError::DegenerateBlade { .. } | BemError::NonFinite { .. } | BemError::NonFiniteLoads { .. }
                ),
                "{radius}: {err}"
            );
        }
    }

    /// Audit finding 4: n = 1e200 or 1e-200 1/s gave K_T = null (NaN) and NaN in blade.vtk with
    /// success; non-finite loads are an error.
    #[test]
    fn non_finite_loads_are_errors() {
        use crate::geometry::propeller::test_support::{pptc, pptc_blade};
        let table = pptc();
        for n_rps in [1e200, 1e-200] {
            let ow = OpenWater {
                n_rps,
                revolutions: 0.5,
                steps_per_revolution: 8,
                align_iterations: 0,
                ..OpenWater::default()
            };
            let err = open_water(&pptc_blade(&table), 4, 4, &ow).unwrap_err();
            assert!(
                matches!(err, BemError::NonFiniteLoads { .. } | BemError::NonFinite { .. }),
                "{n_rps}: {err}"
            );
        }
    }

    /// Audit finding 4: η = J K_T/(2π K_Q) was reported (0.52, 3.1) with K_T and K_Q both
    /// negative. Beyond the zero-thrust advance ratio (J ≈ 1.6 for the PPTC) there is none.
    #[test]
    fn efficiency_is_undefined_without_thrust() {
        use crate::geometry::propeller::test_support::{pptc, pptc_blade};
        let table = pptc();
        let ow = OpenWater {
            j: 2.2,
            revolutions: 1.0,
            steps_per_revolution: 12,
            align_iterations: 0,
            ..OpenWater::default()
        };
        let r = open_water(&pptc_blade(&table), 6, 6, &ow).unwrap();
        assert!(r.kt < 0.0 && r.eta.is_none(), "{} {} {:?}", r.kt, r.kq, r.eta);
        let r = open_water(&pptc_blade(&table), 6, 6, &OpenWater { j: 1.0, ..ow }).unwrap();
        assert!(r.kt > 0.0 && r.kq > 0.0 && r.eta.is_some_and(|eta| eta > 0.0 && eta < 1.0));
    }

    /// Audit finding 3: 1e11 radial panels, wake steps or blades aborted with "memory allocation
    /// failed"; the footprint is estimated without allocating and refused beyond the budget.
    /// The estimate of the PPTC's paper mesh (60 × 25, 3 turns × 30 steps, 5 blades) is its
    /// dense matrices' 48 N² = 126 MB and the copies' 8 MB.
    #[test]
    fn oversized_problems_are_refused_before_allocating() {
        use crate::geometry::propeller::test_support::{pptc, pptc_blade};
        let paper = footprint(30, 25, &OpenWater::default(), None);
        assert!((paper.n_body - 1620.0).abs() < 0.5 && (paper.n_wake - 25.0 * 96.0).abs() < 0.5);
        assert!(paper.bytes > 1.2e8 && paper.bytes < 1.5e8, "{}", paper.bytes);
        let table = pptc();
        let blade = pptc_blade(&table);
        let huge = [
            (4, 100_000_000_000, OpenWater::default()),
            (
                4,
                4,
                OpenWater {
                    steps_per_revolution: 100_000_000_000,
                    ..OpenWater::default()
                },
            ),
            (
                4,
                4,
                OpenWater {
                    blades: 100_000_000,
                    ..OpenWater::default()
                },
            ),
        ];
        for (n_half, n_radial, ow) in huge {
            let err = open_water(&blade, n_half, n_radial, &ow).unwrap_err();
            assert!(matches!(err, BemError::TooLarge { .. }), "{err}");
        }
        let one_strip = open_water(&blade, 4, 1, &OpenWater::default()).unwrap_err();
        assert!(one_strip.to_string().contains("radial panels"), "{one_strip}");
        let fast = open_water(
            &blade,
            4,
            4,
            &OpenWater {
                j: 6.0,
                ..OpenWater::default()
            },
        )
        .unwrap_err();
        assert!(fast.to_string().contains("J in (0, 5]"), "{fast}");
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

    #[test]
    fn transitional_friction_is_laminar_then_turbulent_with_continuous_momentum_thickness() {
        let model = Friction::Transitional { re_transition: 5e5 };
        // Laminar part: Blasius (the same expression, so equal to rounding).
        assert!((model.cf(1e5) - 0.664 / 1e5f64.sqrt()).abs() < 1e-18);
        // The virtual origin: its turbulent momentum thickness equals the laminar one at the
        // transition, Re_θ = 0.664 √5e5 = 469.5, to the bisection's 80 halvings (far below 1e-12).
        let re_e = virtual_origin_re(5e5);
        let re_theta = 0.5 * re_e * 0.455 / re_e.log10().powf(2.58);
        assert!((re_theta / (0.664 * 5e5f64.sqrt()) - 1.0).abs() < 1e-12, "{re_theta}");
        // A turbulent layer is thicker at equal length: the origin lies downstream of the leading
        // edge (Re_e < Re_tr), and c_f jumps up at the transition (Blasius 9.4e-4 → turbulent).
        assert!(re_e > 1e4 && re_e < 5e5, "{re_e}");
        let (below, above) = (model.cf(5e5 * (1.0 - 1e-9)), model.cf(5e5));
        assert!(
            above > 3.0 * below && (above - turbulent_cf(re_e)).abs() < 1e-15,
            "{below} {above}"
        );
        // Far downstream the turbulent part approaches the fully turbulent plate from above
        // (its virtual origin is behind the leading edge): within 10 % at Re_x = 1e8.
        let far = model.cf(1e8) / Friction::Schlichting.cf(1e8);
        assert!(far > 1.0 && far < 1.1, "{far}");
        // Below the transition the friction is well below the fully turbulent plate's (the
        // model's point): at Re_x = 4e5, 1.05e-3 against 4.3e-3.
        assert!(model.cf(4e5) < 0.3 * Friction::Schlichting.cf(4e5));
    }

    /// The alignment's pitch is the transit pitch of the circumferential mean flow. In the field
    /// u_x = U₀ + U₁x, u_t = Ωr(1 + B cos Zθ) (blade frame, lines from x = 0), a particle of the
    /// mean flow advances Δx = ∫ r u_x/u_t dθ over a revolution, so the fixed point of the
    /// alignment is P = 2π(U₀ + U₁P/2)/Ω, i.e. P* = 2πU₀/(Ω − πU₁), at every radius, whatever
    /// the blade-frequency term B (the mean of M ≥ 2 points over a blade spacing cancels it
    /// exactly). The stations' midpoint rule is exact for a linear u_x and the quadratic fit for
    /// a constant, so only rounding and the relaxation's remainder (½ per iteration, 80
    /// iterations) are left: 1e-12 relative. Samples all at the trailing edge would give 2πU₀/Ω
    /// (−7 % here), and the flow at single points about ⟨1/(1 + B cos Zθ)⟩ = 1/√(1 − B²) times
    /// P* (measured with one point per station: +16 % at B = ½).
    #[test]
    fn alignment_takes_the_transit_pitch_of_the_circumferential_mean_flow() {
        let (u0, u1, omega, blades) = (3.0, 2.0, 90.0, 5);
        let want = TAU * u0 / (omega - PI * u1);
        let te: Vec<Vec3> = (0..6)
            .map(|i| {
                let r = 0.04 + 0.017 * i as f64;
                Vec3::new(0.0, r * 0.3f64.cos(), r * 0.3f64.sin())
            })
            .collect();
        for b in [0.0, 0.5] {
            let flow = |x: Vec3, _core: f64| {
                let theta = x.z.atan2(x.y);
                let w = omega * (1.0 + b * (blades as f64 * theta).cos());
                // u_t = −u·e_θ = w r: u = −w r e_θ = w (0, z, −y).
                Vec3::new(u0 + u1 * x.x, w * x.z, -w * x.y)
            };
            let mut pitch = vec![0.2; te.len()];
            for _ in 0..80 {
                align(&mut pitch, &te, blades, false, &flow);
            }
            for p in &pitch {
                assert!((p / want - 1.0).abs() < 1e-12, "B = {b}: {p} against {want}");
            }
        }
    }

    #[test]
    fn ring_velocity_matches_the_doublet_panel() {
        let p = Panel::new([
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.1, 0.0),
            Vec3::new(1.2, 1.0, 0.05),
            Vec3::new(-0.1, 0.9, 0.0),
        ])
        .unwrap();
        for x in [
            Vec3::new(0.3, 0.4, 0.2),
            Vec3::new(2.0, -1.0, -0.5),
            Vec3::new(0.5, 0.5, 1e-3),
        ] {
            let a = ring_velocity(&p.vertices, x, 0.0);
            let b = influence(&p, x, Side::Outer, 1e9).doublet_u;
            eprintln!("{a:?} {b:?}");
            assert!((a - b).norm() < 1e-12 * b.norm().max(1.0));
        }
    }
}
