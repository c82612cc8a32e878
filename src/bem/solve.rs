//! The internal Dirichlet (Morino) panel method for a non-lifting body (Katz & Plotkin 2001
//! §12.3; DESIGN §5.2). With the perturbation potential φ = 0 inside the body, Green's third
//! identity at the collocation point x_i (the centroid of panel i, approached from inside) reads
//!
//! Σ_j μ_j Φ^D_ij + Σ_j σ_j Φ^S_ij = 0,   σ_j = −(V_∞ + u_ext)·n_j,
//!
//! with Φ^D, Φ^S the unit doublet and source potentials of [`influence`] (Φ^D_ii = −1/2 from the
//! inner side) and μ_j = φ_j the outer perturbation potential. The dense system is factorised once
//! (faer, partial-pivoting LU). On the surface the velocity is the tangential free stream plus the
//! surface gradient of μ, which is fitted by least squares over each panel's grid neighbours in its
//! tangent plane; Cp = 1 − |V|²/|V_∞|².

use faer::Mat;
use faer::linalg::solvers::Solve;
use rayon::prelude::{IntoParallelIterator, ParallelIterator};

use crate::bem::BemError;
use crate::bem::influence::{DEFAULT_FAR, Side, influence};
use crate::geometry::mesh::{Mesh, Vec3};

/// A solved non-lifting flow.
#[derive(Clone, Debug)]
pub struct Solution {
    /// Doublet strength μ (the outer perturbation potential) of each panel.
    pub mu: Vec<f64>,
    /// Source strength σ of each panel.
    pub sigma: Vec<f64>,
    /// Surface velocity at each centroid (tangential: the normal part is zero by construction).
    pub velocity: Vec<Vec3>,
    /// Pressure coefficient 1 − |V|²/|V_∞|².
    pub cp: Vec<f64>,
}

/// The influence matrices (row i: collocation point of panel i, column j: panel j).
#[derive(Clone, Debug)]
pub struct Matrices {
    /// Unit-doublet potentials Φ^D (inner side on the diagonal).
    pub doublet: Mat<f64>,
    /// Unit-source potentials Φ^S.
    pub source: Mat<f64>,
}

/// Assembles Φ^D and Φ^S for `mesh` (in parallel over rows), far-field point approximations beyond
/// `far` panel diameters.
pub fn assemble(mesh: &Mesh, far: f64) -> Matrices {
    let n = mesh.len();
    let rows: Vec<Vec<(f64, f64)>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let x = mesh.panels[i].centroid;
            mesh.panels
                .iter()
                .enumerate()
                .map(|(j, panel)| {
                    let side = if i == j { Side::Inner } else { Side::Outer };
                    let f = influence(panel, x, side, far);
                    (f.doublet_phi, f.source_phi)
                })
                .collect()
        })
        .collect();
    Matrices {
        doublet: Mat::from_fn(n, n, |i, j| rows[i][j].0),
        source: Mat::from_fn(n, n, |i, j| rows[i][j].1),
    }
}

/// Solves the flow about `mesh` in the uniform stream `freestream`.
///
/// # Errors
/// [`BemError::EmptyMesh`], [`BemError::NonFinite`] for a non-finite stream or vertex,
/// [`BemError::Singular`] when the system has no finite solution.
pub fn solve_nonlifting(mesh: &Mesh, freestream: Vec3) -> Result<Solution, BemError> {
    if mesh.is_empty() {
        return Err(BemError::EmptyMesh);
    }
    for (what, v) in [("free stream", freestream)] {
        if let Some(bad) = v.iter().find(|c| !c.is_finite()) {
            return Err(BemError::NonFinite { what, value: *bad });
        }
    }
    if let Some(bad) = mesh
        .panels
        .iter()
        .flat_map(|p| p.vertices.iter().flat_map(|v| v.iter()))
        .find(|c| !c.is_finite())
    {
        return Err(BemError::NonFinite {
            what: "a panel vertex",
            value: *bad,
        });
    }
    let n = mesh.len();
    let m = assemble(mesh, DEFAULT_FAR);
    let sigma: Vec<f64> = mesh.panels.iter().map(|p| -freestream.dot(&p.normal)).collect();
    let sigma_col = Mat::from_fn(n, 1, |i, _| sigma[i]);
    let mut rhs = -(&m.source * &sigma_col);
    let lu = m.doublet.partial_piv_lu();
    lu.solve_in_place(&mut rhs);
    let mu: Vec<f64> = (0..n).map(|i| rhs[(i, 0)]).collect();
    if mu.iter().any(|v| !v.is_finite()) {
        return Err(BemError::Singular);
    }
    let speed2 = freestream.norm_squared();
    let velocity: Vec<Vec3> = (0..n)
        .map(|k| {
            let normal = mesh.panels[k].normal;
            freestream - normal * normal.dot(&freestream) + surface_gradient(mesh, &mu, k)
        })
        .collect();
    let cp = velocity
        .iter()
        .map(|v| {
            if speed2 > 0.0 {
                1.0 - v.norm_squared() / speed2
            } else {
                0.0
            }
        })
        .collect();
    Ok(Solution {
        mu,
        sigma,
        velocity,
        cp,
    })
}

/// The tangential gradient of the panel values `f` at panel `k`: least squares over its grid
/// neighbours' centroids projected onto the tangent plane (second order on a smooth, regular
/// mesh, where the stencil is symmetric). Zero when fewer than two neighbours span the plane.
pub fn surface_gradient(mesh: &Mesh, f: &[f64], k: usize) -> Vec3 {
    let panel = &mesh.panels[k];
    let n = panel.normal;
    // An orthonormal tangent frame.
    let helper = if n.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
    let t1 = n.cross(&helper).normalize();
    let t2 = n.cross(&t1);
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for j in mesh.neighbours(k) {
        let d = mesh.panels[j].centroid - panel.centroid;
        let (x, y) = (d.dot(&t1), d.dot(&t2));
        let df = f[j] - f[k];
        a11 += x * x;
        a12 += x * y;
        a22 += y * y;
        b1 += x * df;
        b2 += y * df;
    }
    let det = a11 * a22 - a12 * a12;
    if !(det.abs() > 1e-12 * (a11 + a22).powi(2)) {
        return Vec3::zeros();
    }
    let g1 = (a22 * b1 - a12 * b2) / det;
    let g2 = (a11 * b2 - a12 * b1) / det;
    t1 * g1 + t2 * g2
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::sphere;

    /// Largest |Cp − (1 − 9/4 sin²θ)| over the panels of a sphere mesh in a unit stream along x.
    fn sphere_error(n_polar: usize, n_azimuth: usize) -> f64 {
        let mesh = sphere(1.0, n_polar, n_azimuth);
        let sol = solve_nonlifting(&mesh, Vec3::new(1.0, 0.0, 0.0)).unwrap();
        mesh.panels
            .iter()
            .zip(&sol.cp)
            .map(|(p, cp)| {
                let x = p.centroid.normalize();
                let sin2 = 1.0 - x.x * x.x;
                (cp - (1.0 - 2.25 * sin2)).abs()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn sphere_pressure_converges_to_the_potential_flow() {
        // Cp = 1 − (9/4) sin²θ for the sphere (Katz & Plotkin §3.12). The low-order method's error
        // is O(h²): the flat panels' inscribed geometry and the μ gradient stencil. The issue asks
        // ≤ 1 % at about 2000 panels.
        let coarse = sphere_error(16, 20);
        let medium = sphere_error(24, 32);
        let fine = sphere_error(40, 50);
        eprintln!("sphere max |ΔCp|: {coarse:.3e} (320), {medium:.3e} (768), {fine:.3e} (2000)");
        assert!(medium < coarse && fine < medium);
        assert!(fine <= 0.01, "{fine}");
    }

    #[test]
    fn bad_input_is_reported() {
        let mesh = sphere(1.0, 6, 8);
        assert!(matches!(
            solve_nonlifting(&mesh, Vec3::new(f64::NAN, 0.0, 0.0)),
            Err(BemError::NonFinite { .. })
        ));
        let empty = Mesh::from_grid(&vec![vec![Vec3::zeros(); 2]; 2], false);
        assert!(matches!(solve_nonlifting(&empty, Vec3::x()), Err(BemError::EmptyMesh)));
    }
}
