//! The panel method's reference flows (DESIGN §7), shared by the tests and the validation cases
//! `sphere` and `wing`:
//!
//! * a sphere in a uniform stream, against the potential flow Cp = 1 − (9/4) sin²θ (Katz &
//!   Plotkin 2001, §3.12);
//! * the elliptic wing of aspect ratio 6 with NACA 0012 sections and a steady flat wake 50 spans
//!   long, its lift from the integrated pressure and from the wake's circulation
//!   (Kutta–Joukowski, C_L = 2∫Γ dy / (U S)), against lifting-line theory with Helmbold's
//!   aspect-ratio correction.

use vortex_fmm::Images;

use crate::bem::BemError;
use crate::bem::solve::{Kutta, solve_in_field_assembled, solve_nonlifting};
use crate::geometry::mesh::{Panel, Vec3, sphere};
use crate::geometry::wing::Wing;

/// Largest |Cp − (1 − 9/4 sin²θ)| over the panels of a unit sphere of `n_polar` × `n_azimuth`
/// panels in a unit stream along x (θ measured from the stream's axis).
///
/// # Errors
/// [`BemError`] from the solver (a degenerate mesh).
pub fn sphere_cp_error(n_polar: usize, n_azimuth: usize) -> Result<f64, BemError> {
    let mesh = sphere(1.0, n_polar, n_azimuth);
    let sol = solve_nonlifting(&mesh, Vec3::new(1.0, 0.0, 0.0))?;
    Ok(mesh
        .panels
        .iter()
        .zip(&sol.cp)
        .map(|(p, cp)| {
            let x = p.centroid.normalize();
            let sin2 = 1.0 - x.x * x.x;
            (cp - (1.0 - 2.25 * sin2)).abs()
        })
        .fold(0.0, f64::max))
}

/// The lift of the elliptic wing at one angle of attack.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WingLift {
    /// C_L from the integrated surface pressure.
    pub cl_pressure: f64,
    /// C_L from the wake's circulation (Kutta–Joukowski).
    pub cl_kutta_joukowski: f64,
    /// Largest |ΔCp| between the two trailing-edge panels of a strip.
    pub trailing_edge_jump: f64,
    /// Body panels.
    pub panels: usize,
}

/// The elliptic wing (aspect ratio 6, NACA 0012) at `alpha_deg` on a mesh of `n_half` chordwise
/// panels per side and `n_span` spanwise strips, with the Kutta condition `kutta`.
///
/// # Errors
/// [`BemError`] from the wake or the solver.
pub fn elliptic_wing_lift(alpha_deg: f64, n_half: usize, n_span: usize, kutta: Kutta) -> Result<WingLift, BemError> {
    let wing = Wing::elliptic(6.0, 0.12);
    let mesh = wing.mesh(n_half, n_span);
    let a = alpha_deg.to_radians();
    let stream = Vec3::new(a.cos(), 0.0, a.sin());
    let wake = wing.wake(&mesh, n_half, n_span, stream, 50.0 * wing.span)?;
    let sol = solve_in_field_assembled(&mesh, Some(&wake), &Images::none(), &|_| stream, 1.0, kutta, None)?;
    let trailing_edge_jump = wake
        .upper
        .iter()
        .zip(&wake.lower)
        .map(|(&u, &l)| (sol.cp[u] - sol.cp[l]).abs())
        .fold(0.0, f64::max);
    let lift_dir = Vec3::new(-a.sin(), 0.0, a.cos());
    let span_width = |p: &Panel| {
        let (lo, hi) = p
            .vertices
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v.y), hi.max(v.y)));
        hi - lo
    };
    let circulation: f64 = wake
        .panels
        .iter()
        .zip(&sol.wake_mu)
        .map(|(p, g)| g * span_width(p))
        .sum();
    Ok(WingLift {
        cl_pressure: sol.force_coefficient_area(&mesh).dot(&lift_dir) / wing.area(),
        cl_kutta_joukowski: 2.0 * circulation / wing.area(),
        trailing_edge_jump,
        panels: mesh.panels.len(),
    })
}

/// Lifting-line theory with Helmbold's correction for the aspect ratio `aspect`:
/// C_L = a α, a = a₀/(√(1 + k²) + k), k = a₀/(π AR), with the section's potential-flow slope
/// a₀ = 2π(1 + 0.77 t/c) (Abbott & von Doenhoff) for thickness ratio `thickness`. DESIGN §7 quotes
/// Prandtl's thin-wing 2πα/(1 + 2/AR) = 0.411 at AR 6 and 5°; at AR 6 Prandtl's and Helmbold's
/// forms differ by 5 %, which bounds how closely any panel method can be asked to agree.
pub fn helmbold_cl(aspect: f64, thickness: f64, alpha_deg: f64) -> f64 {
    let a0 = std::f64::consts::TAU * (1.0 + 0.77 * thickness);
    let k = a0 / (std::f64::consts::PI * aspect);
    a0 / ((1.0 + k * k).sqrt() + k) * alpha_deg.to_radians()
}
