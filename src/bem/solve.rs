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
//!
//! A lifting body sheds a steady [`Wake`] of doublet panels from its trailing edge, one per
//! spanwise strip, with Morino's linear Kutta condition μ_wake = μ_upper − μ_lower (Morino & Kuo
//! 1974): the wake panel's influence is added to the upper trailing-edge panel's column and
//! subtracted from the lower one's, so the unknowns stay the body's μ.

use faer::Mat;
use faer::linalg::solvers::Solve;
use rayon::prelude::{IntoParallelIterator, ParallelIterator};

use vortex_fmm::{Images, Transform};

use crate::bem::BemError;
use crate::bem::influence::{DEFAULT_FAR, Side, doublet_potential, influence};
use crate::geometry::mesh::{Mesh, Panel, Vec3};

/// A steady trailing wake: one doublet panel per spanwise strip, with the body panels whose
/// doublet jump it carries (μ_wake = μ_upper − μ_lower).
#[derive(Clone, Debug)]
pub struct Wake {
    /// Wake panels (normals on the upper surface's side).
    pub panels: Vec<Panel>,
    /// Upper trailing-edge panel of each strip.
    pub upper: Vec<usize>,
    /// Lower trailing-edge panel of each strip.
    pub lower: Vec<usize>,
}

impl Wake {
    /// A wake of panels from `corners` (any vertex order), panel k carrying
    /// μ(`upper`\[k\]) − μ(`lower`\[k\]), each oriented with its normal on the upper surface's side.
    ///
    /// # Errors
    /// [`BemError::InvalidWake`] for a panel of zero area, a body panel index out of range, or
    /// lengths that differ.
    pub fn from_corners(
        mesh: &Mesh,
        corners: &[[Vec3; 4]],
        upper: &[usize],
        lower: &[usize],
    ) -> Result<Self, BemError> {
        if corners.len() != upper.len() || upper.len() != lower.len() {
            return Err(BemError::InvalidWake {
                what: "one upper and one lower body panel per wake panel",
                index: corners.len().min(upper.len()).min(lower.len()),
            });
        }
        let panels = corners
            .iter()
            .zip(upper.iter().zip(lower))
            .enumerate()
            .map(|(k, (c, (&u, &l)))| {
                if u >= mesh.len() || l >= mesh.len() {
                    return Err(BemError::InvalidWake {
                        what: "a trailing-edge panel index within the mesh",
                        index: k,
                    });
                }
                let mut p = Panel::new(*c).ok_or(BemError::InvalidWake {
                    what: "wake panels of non-zero area",
                    index: k,
                })?;
                let up = mesh.panels[u].normal - mesh.panels[l].normal;
                if p.normal.dot(&up) < 0.0 {
                    p.flip();
                }
                Ok(p)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            panels,
            upper: upper.to_vec(),
            lower: lower.to_vec(),
        })
    }

    /// A flat wake from the trailing-edge points `te` (strip j between te\[j\] and te\[j + 1\]) to
    /// `length` along `direction`, strip j carrying μ(`upper`\[j\]) − μ(`lower`\[j\]).
    ///
    /// # Errors
    /// As [`Wake::from_corners`]; too few trailing-edge points.
    pub fn trailing(
        mesh: &Mesh,
        te: &[Vec3],
        upper: &[usize],
        lower: &[usize],
        direction: Vec3,
        length: f64,
    ) -> Result<Self, BemError> {
        if te.len() != upper.len() + 1 {
            return Err(BemError::InvalidWake {
                what: "one more trailing-edge point than strips",
                index: te.len(),
            });
        }
        let d = direction.normalize() * length;
        let corners: Vec<[Vec3; 4]> = (0..upper.len())
            .map(|j| [te[j], te[j + 1], te[j + 1] + d, te[j] + d])
            .collect();
        Self::from_corners(mesh, &corners, upper, lower)
    }
}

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
    /// Doublet strength of each wake strip (its circulation Γ); empty without a wake.
    pub wake_mu: Vec<f64>,
}

impl Solution {
    /// The pressure force divided by the dynamic pressure ½ρ|V_∞|²: −Σ Cp A n over the panels.
    pub fn force_coefficient_area(&self, mesh: &Mesh) -> Vec3 {
        mesh.panels
            .iter()
            .zip(&self.cp)
            .map(|(p, cp)| -p.normal * (cp * p.area))
            .sum()
    }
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
/// `far` panel diameters. With `images` (identity first), column j sums panel j and its copies:
/// the unknowns of one body (one blade) with the influences of all of them, valid when the flow is
/// symmetric under the images (the copies carry the same μ and σ).
pub fn assemble(mesh: &Mesh, images: &Images, far: f64) -> Matrices {
    assemble_rows(mesh, images, far, |_, _| None)
}

/// [`assemble`] of `mesh` reusing `prev`, the matrices of `prev_mesh` (with the same `images` and
/// `far`): only the entries whose row or column panel differs from `prev_mesh`'s (bit for bit)
/// are computed again, the others copied, so the result equals a fresh assembly bitwise. For a
/// wake-alignment iteration whose body moves in a few panels (the hub's aft block follows the
/// wake's root line) or none. A mesh with another panel count is assembled afresh.
pub fn reassemble(prev: &Matrices, prev_mesh: &Mesh, mesh: &Mesh, images: &Images, far: f64) -> Matrices {
    let n = mesh.len();
    if prev_mesh.len() != n || prev.doublet.nrows() != n || prev.doublet.ncols() != n {
        return assemble(mesh, images, far);
    }
    let changed: Vec<bool> = mesh
        .panels
        .iter()
        .zip(&prev_mesh.panels)
        .map(|(a, b)| !same_bits(a, b))
        .collect();
    assemble_rows(mesh, images, far, |i, j| {
        (!changed[i] && !changed[j]).then(|| (prev.doublet[(i, j)], prev.source[(i, j)]))
    })
}

/// Whether two panels are the same bit for bit (== would equate 0.0 and −0.0, which the
/// influences' angles tell apart).
fn same_bits(a: &Panel, b: &Panel) -> bool {
    let vec_bits = |v: &Vec3| v.map(f64::to_bits);
    a.vertices
        .iter()
        .zip(&b.vertices)
        .all(|(p, q)| vec_bits(p) == vec_bits(q))
        && vec_bits(&a.centroid) == vec_bits(&b.centroid)
        && vec_bits(&a.normal) == vec_bits(&b.normal)
        && a.area.to_bits() == b.area.to_bits()
        && a.diameter.to_bits() == b.diameter.to_bits()
}

/// The matrices of [`assemble`], entry (i, j) taken from `known(i, j)` where it gives one.
fn assemble_rows(
    mesh: &Mesh,
    images: &Images,
    far: f64,
    known: impl Fn(usize, usize) -> Option<(f64, f64)> + Sync,
) -> Matrices {
    let n = mesh.len();
    let copies: Vec<Vec<Panel>> = images.transforms()[1..]
        .iter()
        .map(|t| mesh.panels.iter().map(|p| transformed(p, t)).collect())
        .collect();
    let rows: Vec<Vec<(f64, f64)>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let x = mesh.panels[i].centroid;
            mesh.panels
                .iter()
                .enumerate()
                .map(|(j, panel)| {
                    if let Some(entry) = known(i, j) {
                        return entry;
                    }
                    let side = if i == j { Side::Inner } else { Side::Outer };
                    let f = influence(panel, x, side, far);
                    let (mut d, mut s) = (f.doublet_phi, f.source_phi);
                    for copy in &copies {
                        let g = influence(&copy[j], x, Side::Outer, far);
                        d += g.doublet_phi;
                        s += g.source_phi;
                    }
                    (d, s)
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
    solve(mesh, None, freestream)
}

/// Solves the flow about `mesh` with an optional steady `wake` (Morino's Kutta condition) in the
/// uniform stream `freestream`.
///
/// # Errors
/// As [`solve_nonlifting`].
pub fn solve(mesh: &Mesh, wake: Option<&Wake>, freestream: Vec3) -> Result<Solution, BemError> {
    solve_with_images(mesh, wake, &Images::none(), freestream)
}

/// The image of `panel` under the isometry `t` (vertex order reversed for a reflection, so that
/// the copy's normal is the image of the normal and still points into the fluid).
pub fn transformed(panel: &Panel, t: &Transform) -> Panel {
    let mut vertices = panel.vertices.map(|v| t.point(v));
    if t.det() < 0.0 {
        vertices.reverse();
    }
    Panel {
        vertices,
        centroid: t.point(panel.centroid),
        normal: t.vector(panel.normal),
        area: panel.area,
        diameter: panel.diameter,
    }
}

/// [`solve`] for a body that is one of several symmetric copies (`images`, identity first: Z
/// blades as one blade + Z − 1 rotations, a half wing and its mirror): the unknowns of the body
/// with the influences of all copies and their wakes summed.
///
/// # Errors
/// As [`solve_nonlifting`], and [`BemError::AsymmetricInflow`] when the free stream is not
/// invariant under the images (the copies would not carry the same strengths).
pub fn solve_with_images(
    mesh: &Mesh,
    wake: Option<&Wake>,
    images: &Images,
    freestream: Vec3,
) -> Result<Solution, BemError> {
    if let Some(bad) = freestream.iter().find(|c| !c.is_finite()) {
        return Err(BemError::NonFinite {
            what: "free stream",
            value: *bad,
        });
    }
    solve_in_field(mesh, wake, images, &|_| freestream, freestream.norm())
}

/// [`solve_with_images`] in a steady inflow field `inflow(x)` (the blade-fixed frame's
/// V_A − Ω × x for a propeller), with Cp = (|V_in|² − |q|²)/`reference_speed`², the steady
/// Bernoulli equation in that frame (DESIGN §5.2).
///
/// # Errors
/// As [`solve_with_images`]; [`BemError::AsymmetricInflow`] when V_in(T x) ≠ T V_in(x) at a
/// collocation point for an image T.
pub fn solve_in_field(
    mesh: &Mesh,
    wake: Option<&Wake>,
    images: &Images,
    inflow: &(dyn Fn(Vec3) -> Vec3 + Sync),
    reference_speed: f64,
) -> Result<Solution, BemError> {
    solve_in_field_assembled(mesh, wake, images, inflow, reference_speed, Kutta::Linear, None)
}

/// The Kutta condition at the trailing edge of a lifting body.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Kutta {
    /// Morino's linear condition μ_wake = μ_upper − μ_lower.
    #[default]
    Linear,
    /// The iterative pressure condition: μ_wake = μ_upper − μ_lower + δ with δ per strip such
    /// that the two trailing-edge panels' pressures agree (Newton's method, at most
    /// `iterations` steps, each with one back-substitution per strip for the Jacobian).
    Pressure {
        /// The most Newton steps.
        iterations: usize,
    },
}

/// [`solve_in_field`] with the Kutta condition `kutta`, reusing the body's matrices `body` (from
/// [`assemble`] of the same `mesh` and `images` with [`DEFAULT_FAR`]) when given: then only the
/// wake's part is computed, as in a wake-alignment iteration about a body that does not change.
///
/// # Errors
/// As [`solve_in_field`]; [`BemError::InvalidSetting`] when `body` does not match the mesh.
pub fn solve_in_field_assembled(
    mesh: &Mesh,
    wake: Option<&Wake>,
    images: &Images,
    inflow: &(dyn Fn(Vec3) -> Vec3 + Sync),
    reference_speed: f64,
    kutta: Kutta,
    body: Option<&Matrices>,
) -> Result<Solution, BemError> {
    if let Some(b) = body
        && (b.doublet.nrows() != mesh.len() || b.doublet.ncols() != mesh.len())
    {
        return Err(BemError::InvalidSetting {
            what: "assembled body matrices (their size)",
            value: b.doublet.nrows() as f64,
            hint: "matrices assembled for this mesh (one row and column per panel)",
        });
    }
    if mesh.is_empty() {
        return Err(BemError::EmptyMesh);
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
    let v_in: Vec<Vec3> = mesh.panels.iter().map(|p| inflow(p.centroid)).collect();
    if let Some(bad) = v_in.iter().flat_map(|v| v.iter()).find(|c| !c.is_finite()) {
        return Err(BemError::NonFinite {
            what: "the inflow at a collocation point",
            value: *bad,
        });
    }
    for t in images.transforms() {
        for (p, v) in mesh.panels.iter().zip(&v_in) {
            let image = inflow(t.point(p.centroid));
            if (image - t.vector(*v)).norm() > 1e-10 * v.norm().max(reference_speed) {
                return Err(BemError::AsymmetricInflow);
            }
        }
    }
    let n = mesh.len();
    let mut m = body.cloned().unwrap_or_else(|| assemble(mesh, images, DEFAULT_FAR));
    // Per strip (a pair of trailing-edge panels), the potential its wake panels and their
    // images induce at each collocation point.
    let strips: Vec<(usize, usize)> = wake.map_or_else(Vec::new, |w| {
        let mut pairs: Vec<(usize, usize)> = w.upper.iter().copied().zip(w.lower.iter().copied()).collect();
        pairs.sort_unstable();
        pairs.dedup();
        pairs
    });
    let strip_of: Vec<usize> = wake.map_or_else(Vec::new, |w| {
        w.upper
            .iter()
            .zip(&w.lower)
            .map(|(&u, &l)| strips.partition_point(|&p| p < (u, l)))
            .collect()
    });
    let strip_phi: Vec<Vec<f64>> = match wake {
        None => Vec::new(),
        Some(w) => {
            let wake_copies: Vec<(usize, Panel)> = images
                .transforms()
                .iter()
                .flat_map(|t| w.panels.iter().enumerate().map(move |(k, p)| (k, transformed(p, t))))
                .collect();
            (0..n)
                .into_par_iter()
                .map(|i| {
                    let x = mesh.panels[i].centroid;
                    let mut row = vec![0.0; strips.len()];
                    for (k, p) in &wake_copies {
                        row[strip_of[*k]] += doublet_potential(p, x, Side::Outer, DEFAULT_FAR);
                    }
                    row
                })
                .collect()
        }
    };
    // Morino's condition: the wake's μ is μ_upper − μ_lower, moved into the body's columns.
    for (i, row) in strip_phi.iter().enumerate() {
        for (s, phi) in row.iter().enumerate() {
            m.doublet[(i, strips[s].0)] += phi;
            m.doublet[(i, strips[s].1)] -= phi;
        }
    }
    let sigma: Vec<f64> = mesh.panels.iter().zip(&v_in).map(|(p, v)| -v.dot(&p.normal)).collect();
    let sigma_col = Mat::from_fn(n, 1, |i, _| sigma[i]);
    let mut rhs = -(&m.source * &sigma_col);
    let lu = m.doublet.partial_piv_lu();
    lu.solve_in_place(&mut rhs);
    let mut mu: Vec<f64> = (0..n).map(|i| rhs[(i, 0)]).collect();
    if mu.iter().any(|v| !v.is_finite()) {
        return Err(BemError::Singular);
    }
    let velocity_at = |mu: &[f64], k: usize| {
        let normal = mesh.panels[k].normal;
        v_in[k] - normal * normal.dot(&v_in[k]) + surface_gradient(mesh, mu, k)
    };
    // The iterative pressure Kutta condition: a correction δ_s to each strip's wake μ such that
    // the pressures of its two trailing-edge panels agree; μ(δ) = μ₀ − Σ_s δ_s A⁻¹ w_s is linear
    // in δ (w_s: the strip's wake potentials), the pressure jump is not: Newton's method with
    // the Jacobian by finite differences.
    let mut delta = vec![0.0; strips.len()];
    if let Kutta::Pressure { iterations } = kutta
        && !strips.is_empty()
    {
        let responses: Vec<Vec<f64>> = (0..strips.len())
            .map(|s| {
                let mut col = Mat::from_fn(n, 1, |i, _| strip_phi[i][s]);
                lu.solve_in_place(&mut col);
                (0..n).map(|i| col[(i, 0)]).collect()
            })
            .collect();
        let mu0 = mu.clone();
        let mu_of = |delta: &[f64]| -> Vec<f64> {
            let mut out = mu0.clone();
            for (d, z) in delta.iter().zip(&responses) {
                for (o, zi) in out.iter_mut().zip(z) {
                    *o -= d * zi;
                }
            }
            out
        };
        // ΔCp·|V_ref|² of each strip: |q_lower|² − |q_upper|².
        let jump = |mu: &[f64]| -> Vec<f64> {
            strips
                .iter()
                .map(|&(u, l)| velocity_at(mu, l).norm_squared() - velocity_at(mu, u).norm_squared())
                .collect()
        };
        let scale = reference_speed.max(1e-300).powi(2);
        let norm = |f: &[f64]| f.iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut f = jump(&mu_of(&delta));
        for _ in 0..iterations {
            if f.iter().all(|v| v.abs() < 1e-10 * scale) {
                break;
            }
            let step = 1e-6 * (reference_speed * mesh.panels[0].diameter).max(1e-300);
            let mut jacobian = nalgebra::DMatrix::<f64>::zeros(strips.len(), strips.len());
            for t in 0..strips.len() {
                let mut probe = delta.clone();
                probe[t] += step;
                let ft = jump(&mu_of(&probe));
                for s in 0..strips.len() {
                    jacobian[(s, t)] = (ft[s] - f[s]) / step;
                }
            }
            let Some(update) = jacobian.lu().solve(&nalgebra::DVector::from_column_slice(&f)) else {
                break;
            };
            // Backtracking: the full Newton step, else halves of it, while the jump falls.
            let mut accepted = false;
            let mut fraction = 1.0;
            for _ in 0..8 {
                let trial: Vec<f64> = delta.iter().zip(update.iter()).map(|(d, u)| d - fraction * u).collect();
                let ft = jump(&mu_of(&trial));
                if norm(&ft) < norm(&f) {
                    delta = trial;
                    f = ft;
                    accepted = true;
                    break;
                }
                fraction *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        mu = mu_of(&delta);
        if mu.iter().any(|v| !v.is_finite()) {
            return Err(BemError::Singular);
        }
    }
    let speed2 = reference_speed * reference_speed;
    let velocity: Vec<Vec3> = (0..n).map(|k| velocity_at(&mu, k)).collect();
    let cp = velocity
        .iter()
        .zip(&v_in)
        .map(|(v, vi)| {
            if speed2 > 0.0 {
                (vi.norm_squared() - v.norm_squared()) / speed2
            } else {
                0.0
            }
        })
        .collect();
    let wake_mu = wake.map_or_else(Vec::new, |w| {
        w.upper
            .iter()
            .zip(&w.lower)
            .zip(&strip_of)
            .map(|((&u, &l), &s)| mu[u] - mu[l] + delta[s])
            .collect()
    });
    Ok(Solution {
        mu,
        sigma,
        velocity,
        cp,
        wake_mu,
    })
}

/// The least sin² of the angle between a panel's two grid directions for which
/// [`surface_gradient`] combines both. On the PPTC's tip strip at 8–11 radial panels the
/// trailing-edge panels' directions were within about 1.8° (sin² < 1e-3), and the solve with
/// them gave K_p down to −27 000 and K_T of −2.7 (60 × 10); every panel of the 60 × 25 and finer
/// meshes is above it, so their results are unchanged to the bit.
pub const MIN_STENCIL_SIN2: f64 = 1e-3;

/// The tangential gradient of the panel values `f` at panel `k`, from derivatives along the two
/// grid directions. In each direction the parabola through the panel's centroid and two grid
/// neighbours' (central where both exist, one-sided through the next two otherwise), in the arc
/// length s along the centroids, gives both df/ds and the direction dx/ds (the same three-point
/// weights applied to the positions); the gradient is the tangential vector g with
/// g·(dx/ds) = df/ds in both directions. Neighbours across an edge (normals more than 60° apart:
/// a cap, a sharp leading edge) are not used. The directions are treated separately because
/// panels of large aspect ratio (cosine spacing at the edges of a blade) have near chordwise and
/// far spanwise neighbours: a joint least-squares fit lets the far neighbours' curvature error
/// leak into the accurate direction. When the two directions are nearly parallel (sin² of their
/// angle below [`MIN_STENCIL_SIN2`]) the derivative along the first (chordwise) one alone is kept.
pub fn surface_gradient(mesh: &Mesh, f: &[f64], k: usize) -> Vec3 {
    let panel = &mesh.panels[k];
    let n = panel.normal;
    let (i, j) = (mesh.grid[k].0 as isize, mesh.grid[k].1 as isize);
    let usable = |a: isize, b: isize| {
        mesh.panel_at(a, b)
            .filter(|&m| m != k && mesh.panels[m].normal.dot(&n) > 0.5)
    };
    let centroid = |m: usize| mesh.panels[m].centroid;
    // (tangential dx/ds, df/ds) along the grid direction (di, dj).
    let along = |di: isize, dj: isize| -> Option<(Vec3, f64)> {
        let x0 = panel.centroid;
        let (minus, plus) = (usable(i - di, j - dj), usable(i + di, j + dj));
        let ((m1, s1), (m2, s2)) = match (minus, plus) {
            (Some(a), Some(b)) => ((a, -(centroid(a) - x0).norm()), (b, (centroid(b) - x0).norm())),
            (None, Some(b)) | (Some(b), None) => {
                let sign: isize = if plus.is_some() { 1 } else { -1 };
                let s1 = (centroid(b) - x0).norm() * sign as f64;
                match usable(i + 2 * sign * di, j + 2 * sign * dj) {
                    Some(c) => ((b, s1), (c, s1 + (centroid(c) - centroid(b)).norm() * sign as f64)),
                    None => {
                        let dx = (centroid(b) - x0) / s1;
                        return Some((dx - n * n.dot(&dx), (f[b] - f[k]) / s1));
                    }
                }
            }
            (None, None) => return None,
        };
        // Derivative at s = 0 of the parabola through (0, y0), (s1, y1), (s2, y2).
        let w = s1 * s2 * (s2 - s1);
        if !(w.abs() > 0.0) {
            return None;
        }
        let (w1, w2) = (s2 * s2 / w, -s1 * s1 / w);
        let dx = (centroid(m1) - x0) * w1 + (centroid(m2) - x0) * w2;
        let df = (f[m1] - f[k]) * w1 + (f[m2] - f[k]) * w2;
        Some((dx - n * n.dot(&dx), df))
    };
    let (Some((t1, g1)), Some((t2, g2))) = (along(1, 0), along(0, 1)) else {
        return Vec3::zeros();
    };
    // g = a t1 + b t2 with g·t1 = g1, g·t2 = g2.
    let (a11, a12, a22) = (t1.dot(&t1), t1.dot(&t2), t2.dot(&t2));
    let det = a11 * a22 - a12 * a12;
    if !(det > MIN_STENCIL_SIN2 * a11 * a22) {
        // The two grid directions are nearly parallel (at a skewed tip's trailing edge): the 2 × 2
        // solve would amplify the stencils' errors by 1/sin², so only the derivative along the
        // first (chordwise) direction is kept.
        return if a11 > 0.0 { t1 * (g1 / a11) } else { Vec3::zeros() };
    }
    let a = (a22 * g1 - a12 * g2) / det;
    let b = (a11 * g2 - a12 * g1) / det;
    t1 * a + t2 * b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::sphere;

    fn sphere_error(n_polar: usize, n_azimuth: usize) -> f64 {
        crate::bem::reference::sphere_cp_error(n_polar, n_azimuth).unwrap()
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

    /// CL of the elliptic wing (AR 6, NACA 0012) at angle `alpha_deg`: from the pressure and
    /// by Kutta–Joukowski on the wake.
    pub(crate) fn elliptic_wing_cl(alpha_deg: f64, n_half: usize, n_span: usize) -> (f64, f64) {
        let (p, kj, _) = elliptic_wing_cl_with(alpha_deg, n_half, n_span, Kutta::Linear);
        (p, kj)
    }

    /// [`elliptic_wing_cl`] with the Kutta condition `kutta`, and the largest trailing-edge |ΔCp|.
    pub(crate) fn elliptic_wing_cl_with(alpha_deg: f64, n_half: usize, n_span: usize, kutta: Kutta) -> (f64, f64, f64) {
        let l = crate::bem::reference::elliptic_wing_lift(alpha_deg, n_half, n_span, kutta).unwrap();
        (l.cl_pressure, l.cl_kutta_joukowski, l.trailing_edge_jump)
    }

    #[test]
    fn reassembly_after_moving_some_panels_equals_a_fresh_assembly() {
        // Entry (i, j) depends on panels i and j alone, so recomputing the rows and columns of the
        // moved panels and copying the rest gives a fresh assembly's bits. Moved: a few panels of
        // the mesh (as the hub's aft block moves); unchanged: nothing recomputed but equal all the
        // same; and a mesh of another size is assembled afresh.
        let (mesh, _) = blade();
        let images = Images::rotational(3, Vec3::x(), Vec3::zeros()).unwrap();
        let before = assemble(&mesh, &images, DEFAULT_FAR);
        let mut moved = mesh.clone();
        let shift = Transform::translation(Vec3::new(0.0, 0.0, 1e-3));
        for k in [0, 7, 40, moved.len() - 1] {
            moved.panels[k] = transformed(&moved.panels[k], &shift);
        }
        let equal = |a: &Matrices, b: &Matrices| {
            let n = a.doublet.nrows();
            (0..n).all(|i| {
                (0..n).all(|j| {
                    a.doublet[(i, j)].to_bits() == b.doublet[(i, j)].to_bits()
                        && a.source[(i, j)].to_bits() == b.source[(i, j)].to_bits()
                })
            })
        };
        let fresh = assemble(&moved, &images, DEFAULT_FAR);
        assert!(!equal(&fresh, &before), "the moved panels must change the matrices");
        assert!(equal(&reassemble(&before, &mesh, &moved, &images, DEFAULT_FAR), &fresh));
        assert!(equal(&reassemble(&before, &mesh, &mesh, &images, DEFAULT_FAR), &before));
        let small = crate::geometry::wing::Wing::elliptic(6.0, 0.12).mesh(4, 4);
        let other = reassemble(&before, &mesh, &small, &images, DEFAULT_FAR);
        assert!(equal(&other, &assemble(&small, &images, DEFAULT_FAR)));
    }

    #[test]
    fn reused_body_matrices_give_the_same_solution() {
        // The alignment iteration reuses the body's matrices: the same numbers as assembling
        // them again (bitwise: the same deterministic sums), and a mismatched set is refused.
        let (mesh, wake) = blade();
        let images = Images::rotational(3, Vec3::x(), Vec3::zeros()).unwrap();
        let stream = |_: Vec3| Vec3::new(1.0, 0.0, 0.0);
        let body = assemble(&mesh, &images, DEFAULT_FAR);
        let fresh = solve_in_field_assembled(&mesh, Some(&wake), &images, &stream, 1.0, Kutta::Linear, None).unwrap();
        let reused =
            solve_in_field_assembled(&mesh, Some(&wake), &images, &stream, 1.0, Kutta::Linear, Some(&body)).unwrap();
        assert_eq!(fresh.mu, reused.mu);
        let small = crate::geometry::wing::Wing::elliptic(6.0, 0.12).mesh(4, 4);
        let other = assemble(&small, &Images::none(), DEFAULT_FAR);
        let err = solve_in_field_assembled(&mesh, Some(&wake), &images, &stream, 1.0, Kutta::Linear, Some(&other));
        assert!(matches!(err, Err(BemError::InvalidSetting { .. })));
    }

    #[test]
    fn pressure_kutta_closes_the_trailing_edge_pressure_jump() {
        // Morino's linear condition leaves a pressure jump between the two trailing-edge panels
        // of each strip (measured max |ΔCp| 0.156 at 768 panels); the iterative condition closes
        // it to round-off (measured 8e-13) and moves the lift by +0.3 % (a small change: the
        // linear condition is already close for a thin, untwisted wing).
        let (cl_linear, _, jump_linear) = elliptic_wing_cl_with(5.0, 16, 24, Kutta::Linear);
        let (cl, kj, jump) = elliptic_wing_cl_with(5.0, 16, 24, Kutta::Pressure { iterations: 10 });
        assert!(jump_linear > 0.05 && jump < 1e-9, "{jump_linear} {jump}");
        assert!((cl / cl_linear - 1.0).abs() < 0.01, "{cl} {cl_linear}");
        assert!((kj / cl - 1.0).abs() < 0.05, "{kj} {cl}");
    }

    #[test]
    fn elliptic_wing_converges_with_the_mesh() {
        // The lift from the integrated pressure and the lift from the wake's circulation
        // (Kutta–Joukowski) are two discretisations of the same force: their gap falls with the
        // mesh (measured 1.5e-2, 1.3e-2, 3.1e-3 at 320, 768, 1728 panels; 1e-4 at 3072), and
        // Kutta–Joukowski itself moves by less than 0.5 % between the three meshes.
        let meshes = [(10, 16), (16, 24), (24, 36)];
        let cl: Vec<(f64, f64)> = meshes.iter().map(|&(a, b)| elliptic_wing_cl(5.0, a, b)).collect();
        eprintln!("elliptic wing CL (pressure, KJ): {cl:?}");
        let gap: Vec<f64> = cl.iter().map(|(p, kj)| (p - kj).abs() / kj).collect();
        assert!(gap[1] < gap[0] && gap[2] < gap[1] && gap[2] < 0.01, "{gap:?}");
        assert!(cl.iter().all(|c| (c.1 / cl[2].1 - 1.0).abs() < 5e-3), "{cl:?}");
    }

    #[test]
    fn elliptic_wing_lift_against_lifting_line_theory() {
        // Lifting-line theory with Helmbold's correction for the aspect ratio (DESIGN §7 gives the
        // thin-wing Prandtl value 0.411): a = a₀/(√(1 + k²) + k), k = a₀/(π AR), with the section's
        // potential-flow slope a₀ = 2π(1 + 0.77 t/c) for NACA 0012 (Abbott & von Doenhoff): at 5°,
        // CL = 0.419. Lifting-line theory itself is an approximation at AR 6 (Prandtl's 0.439 and
        // Helmbold's differ by 5 %), so the panel method is asked to fall within 5 % of Helmbold.
        let helmbold = crate::bem::reference::helmbold_cl(6.0, 0.12, 5.0);
        let (cl, kj) = elliptic_wing_cl(5.0, 16, 24);
        eprintln!("elliptic AR 6, 5°: CL pressure {cl:.4}, Kutta–Joukowski {kj:.4}, Helmbold {helmbold:.4}");
        assert!((cl / helmbold - 1.0).abs() < 0.05, "{cl} vs {helmbold}");
        assert!((kj / helmbold - 1.0).abs() < 0.05, "{kj} vs {helmbold}");
        // Linear in small angles and zero at zero angle for the symmetric section.
        let (cl2, _) = elliptic_wing_cl(2.5, 16, 24);
        let (cl0, _) = elliptic_wing_cl(0.0, 16, 24);
        assert!(cl0.abs() < 1e-10, "{cl0}");
        assert!((cl2 / cl - 0.5).abs() < 0.01, "{cl2} vs {cl}");
    }

    /// A pitched elliptic wing with its span along y, moved out to start at y = 0.5, and its wake.
    fn blade() -> (Mesh, Wake) {
        use crate::geometry::wing::Wing;
        let wing = Wing::elliptic(6.0, 0.12);
        let (n_half, n_span) = (8, 10);
        let mesh = wing.mesh(n_half, n_span);
        let wake = wing.wake(&mesh, n_half, n_span, Vec3::x(), 20.0 * wing.span).unwrap();
        let pitch = Transform::rotation_about(Vec3::y(), Vec3::new(0.25, 0.0, 0.0), -6f64.to_radians());
        let out = Transform::translation(Vec3::new(0.0, 0.5 + 0.5 * wing.span, 0.0)).after(&pitch);
        let moved = mesh.transformed(&out);
        let moved_wake = Wake {
            panels: wake.panels.iter().map(|p| transformed(p, &out)).collect(),
            ..wake
        };
        (moved, moved_wake)
    }

    #[test]
    fn rotational_images_equal_the_explicit_arrangement() {
        // Three pitched wings around the x axis in a stream along it (a three-bladed "propeller"
        // at zero advance rotation): one wing + two rotated images must give the μ of the explicit
        // three-wing mesh, up to the round-off of summing the same influences in another order.
        let (mesh, wake) = blade();
        let images = Images::rotational(3, Vec3::x(), Vec3::zeros()).unwrap();
        let stream = Vec3::x();
        let one = solve_with_images(&mesh, Some(&wake), &images, stream).unwrap();
        let copies: Vec<Mesh> = images.transforms().iter().map(|t| mesh.transformed(t)).collect();
        let full_mesh = Mesh::join(&copies);
        let n = mesh.len();
        let full_wake = Wake {
            panels: images
                .transforms()
                .iter()
                .flat_map(|t| wake.panels.iter().map(move |p| transformed(p, t)))
                .collect(),
            upper: (0..3).flat_map(|c| wake.upper.iter().map(move |u| u + c * n)).collect(),
            lower: (0..3).flat_map(|c| wake.lower.iter().map(move |l| l + c * n)).collect(),
        };
        let full = solve(&full_mesh, Some(&full_wake), stream).unwrap();
        let scale = one.mu.iter().map(|m| m.abs()).fold(0.0, f64::max);
        assert!(scale > 1e-3, "the pitched wings lift");
        for c in 0..3 {
            for k in 0..n {
                assert!(
                    (full.mu[k + c * n] - one.mu[k]).abs() <= 1e-9 * scale,
                    "copy {c} panel {k}"
                );
            }
        }
        // The same total force per blade along the axis (thrust-like) from the pressures.
        let f_one = one.force_coefficient_area(&mesh).x;
        let f_full = full.force_coefficient_area(&full_mesh).x / 3.0;
        assert!(
            (f_one - f_full).abs() <= 1e-6 * f_one.abs().max(1e-3),
            "{f_one} vs {f_full}"
        );
        // One-fold images change nothing; a stream across the axis is refused.
        let plain = solve(&mesh, Some(&wake), stream).unwrap();
        let z1 = solve_with_images(
            &mesh,
            Some(&wake),
            &Images::rotational(1, Vec3::x(), Vec3::zeros()).unwrap(),
            stream,
        )
        .unwrap();
        assert_eq!(plain.mu, z1.mu);
        assert!(matches!(
            solve_with_images(&mesh, Some(&wake), &images, Vec3::new(1.0, 0.1, 0.0)),
            Err(BemError::AsymmetricInflow)
        ));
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
