//! Redistribution (remeshing) of particle strengths onto a Cartesian lattice with Monaghan's (1985)
//! M4′ kernel (DESIGN §5.3), applied as a tensor product over the 4×4×4 nodes around a particle:
//!
//! W(s) = 1 − 5s²/2 + 3|s|³/2 (|s| ≤ 1),  (2 − |s|)² (1 − |s|)/2 (1 < |s| ≤ 2),  0 beyond.
//!
//! W reproduces polynomials up to degree 2, so Σα, the linear impulse ½Σ x×α (first moments) and
//! the second moments in the angular impulse are conserved by the interpolation itself (to
//! round-off); dropping the nodes below a relative strength threshold is the only loss, and is
//! reported. New particles sit on the nodes with volume h³.

use rayon::prelude::{IntoParallelRefIterator, ParallelIterator};
use vortex_fmm::Vec3;

use crate::vpm::deposit::{DENSE_NODES_PER_CONTRIBUTION, Reach, deposit};
use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;

/// Particles farther than this many lattice spacings from the lattice's origin are kept as they
/// are: beyond 2⁵⁰ the node indices (and a stencil's offsets from them) would no longer be exact in
/// f64, and near 2⁶³ they would overflow.
pub const MAX_LATTICE_COORDINATE: f64 = 1_125_899_906_842_624.0;

/// Keeps the particles no stencil reached (outside the region, or off the lattice), in order.
fn keep_unreached(p: &mut Particles, reach: &[Option<Reach>]) {
    let mut index = 0;
    p.retain(|_, _, _| {
        let keep = reach[index].is_none();
        index += 1;
        keep
    });
}

/// The M4′ weight W(s).
pub fn m4prime(s: f64) -> f64 {
    let a = s.abs();
    if a <= 1.0 {
        1.0 - 2.5 * a * a + 1.5 * a * a * a
    } else if a <= 2.0 {
        0.5 * (2.0 - a) * (2.0 - a) * (1.0 - a)
    } else {
        0.0
    }
}

/// A Cartesian lattice: nodes at origin + h (i, j, k).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lattice {
    /// Spacing h.
    pub h: f64,
    /// A node.
    pub origin: Vec3,
}

/// What a redistribution did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RemeshReport {
    /// Particles redistributed.
    pub redistributed: usize,
    /// Particles kept as they were (outside the region).
    pub kept: usize,
    /// Lattice particles created.
    pub created: usize,
    /// Nodes dropped below the threshold.
    pub dropped: usize,
    /// Σ|α| of the dropped nodes over Σ|α| of all nodes.
    pub dropped_fraction: f64,
}

impl Lattice {
    /// A lattice of spacing `h` through `origin`.
    ///
    /// # Errors
    /// [`VpmError::InvalidSetting`] unless h is finite and > 0.
    pub fn new(h: f64, origin: Vec3) -> Result<Self, VpmError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(VpmError::InvalidSetting {
                what: "lattice spacing h",
                value: h,
                hint: "a finite length > 0, typically σ/1.2 to σ/1.5",
            });
        }
        Ok(Self { h, origin })
    }

    /// Redistributes the particles for which `region(x)` holds onto the lattice, keeps the others
    /// (and any farther than [`MAX_LATTICE_COORDINATE`] spacings from the origin), and drops nodes
    /// with |α| below `threshold` × the largest node |α|.
    ///
    /// Runs on the rayon pool; the result is bitwise the same for any number of threads (each
    /// node sums its particles in index order: `deposit.rs`).
    pub fn remesh(&self, p: &mut Particles, threshold: f64, region: impl Fn(Vec3) -> bool + Sync) -> RemeshReport {
        let h = self.h;
        let reach: Vec<Option<Reach>> =
            p.x.par_iter()
                .map(|&x| {
                    let s = (x - self.origin) / h;
                    (region(x) && s.iter().all(|c| c.abs() < MAX_LATTICE_COORDINATE)).then(|| {
                        let lo = [s.x.floor() as i64 - 1, s.y.floor() as i64 - 1, s.z.floor() as i64 - 1];
                        Reach {
                            lo,
                            hi: lo.map(|c| c + 3),
                        }
                    })
                })
                .collect();
        let mut report = RemeshReport {
            redistributed: reach.iter().flatten().count(),
            ..RemeshReport::default()
        };
        let nodes = deposit(&reach, 64, &[0, 1, 2], DENSE_NODES_PER_CONTRIBUTION, |i, sink| {
            let Some(Reach { lo: base, .. }) = reach[i] else {
                return;
            };
            let s = (p.x[i] - self.origin) / h;
            let mut w = [[0.0; 4]; 3];
            for (axis, wa) in w.iter_mut().enumerate() {
                for (k, wk) in wa.iter_mut().enumerate() {
                    *wk = m4prime(s[axis] - (base[axis] + k as i64) as f64);
                }
            }
            let a = p.alpha[i];
            for (a_i, wx) in w[0].iter().enumerate() {
                for (b_i, wy) in w[1].iter().enumerate() {
                    let wxy = wx * wy;
                    for (c_i, wz) in w[2].iter().enumerate() {
                        let key = [base[0] + a_i as i64, base[1] + b_i as i64, base[2] + c_i as i64];
                        sink.add(key, a * (wxy * wz));
                    }
                }
            }
        });
        keep_unreached(p, &reach);
        report.kept = p.len();
        let max = nodes.iter().map(|(_, a)| a.norm()).fold(0.0, f64::max);
        let (mut total, mut lost) = (0.0, 0.0);
        let volume = h * h * h;
        for (key, a) in nodes {
            let m = a.norm();
            total += m;
            if m < threshold * max || m == 0.0 {
                report.dropped += 1;
                lost += m;
                continue;
            }
            let x = self.origin + Vec3::new(key[0] as f64, key[1] as f64, key[2] as f64) * h;
            p.push(x, a, volume);
            report.created += 1;
        }
        report.dropped_fraction = if total > 0.0 { lost / total } else { 0.0 };
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// M4′ is a partition of unity and reproduces s and s² on the integers (the moment conditions
    /// behind the conservation of Σα and the impulses): to round-off for any offset.
    #[test]
    fn m4prime_moments() {
        for k in 0..50 {
            let s = k as f64 / 50.0;
            let m = |p: i32| -> f64 { (-3..=3).map(|j| (s - j as f64).powi(p) * m4prime(s - j as f64)).sum() };
            assert!((m(0) - 1.0).abs() < 1e-15);
            assert!(m(1).abs() < 1e-15);
            assert!(m(2).abs() < 1e-15);
        }
        // Interpolating: 1 at its own node, 0 at the others, compact support of 2.
        assert!((m4prime(0.0) - 1.0).abs() < 1e-16 && m4prime(1.0).abs() < 1e-16 && m4prime(2.0).abs() < 1e-16);
        assert!(m4prime(2.5).abs() < 1e-300 && m4prime(-3.0).abs() < 1e-300);
    }
}

/// The propeller's sector lattice (paper §3.2, Figure 3): one of Z sectors about `axis`, cut into
/// cells of axial and radial size h; every radial strip j (r in [j h, (j+1) h]) is cut into
/// n_j = max(1, round((j + ½) Δθ)) tangential cells of angle Δθ/n_j (Δθ = 2π/Z), so that each cell's
/// arc is ≈ h. New particles sit at the cell centres with the cell's volume h² (j + ½) h Δθ/n_j.
///
/// Interpolation is M4′ in the axial index, the radial strip index and, inside each strip, the
/// tangential index, applied to the strengths' cylindrical components (α_axial, α_r, α_θ), which
/// a rotation about the axis leaves unchanged: so the tangential stencil wraps across the sector's
/// periodic faces (a particle near one face feeds the cells at the other), and a particle that has
/// left the sector re-enters it rotated. Weights of strips inside the axis (j < 0) are folded onto
/// the first strip, which keeps the strength but not the radial moment there. Only particles at or
/// behind `x_start` (axial coordinate, the paper's x_rds) are redistributed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SectorLattice {
    /// Cell size h.
    pub h: f64,
    /// Unit axis (axial direction).
    pub axis: Vec3,
    /// A point of the axis; axial coordinates are measured from it.
    pub origin: Vec3,
    /// Unit direction ⊥ axis where the sector starts (θ = 0).
    pub e1: Vec3,
    /// Number of sectors Z (the sector spans 2π/Z).
    pub z: usize,
    /// Axial coordinate where redistribution begins.
    pub x_start: f64,
}

impl SectorLattice {
    /// A sector lattice; `e1` is made orthogonal to the axis.
    ///
    /// # Errors
    /// [`VpmError::InvalidSetting`] for h not finite and > 0, Z = 0, a zero axis, or `e1` parallel
    /// to the axis.
    pub fn new(h: f64, axis: Vec3, origin: Vec3, e1: Vec3, z: usize, x_start: f64) -> Result<Self, VpmError> {
        let bad = |what, value, hint| Err(VpmError::InvalidSetting { what, value, hint });
        if !(h.is_finite() && h > 0.0) {
            return bad("sector lattice spacing h", h, "a finite length > 0");
        }
        if z == 0 {
            return bad("sector count Z", 0.0, "at least 1 (the number of blades)");
        }
        let n = axis.norm();
        if !(n > 0.0 && n.is_finite()) {
            return bad("sector axis length", n, "a non-zero direction");
        }
        let axis = axis / n;
        let e1 = e1 - axis * e1.dot(&axis);
        if !(e1.norm() > 1e-12) {
            return bad(
                "sector start direction (component ⊥ axis)",
                e1.norm(),
                "a direction not parallel to the axis",
            );
        }
        Ok(Self {
            h,
            axis,
            origin,
            e1: e1.normalize(),
            z,
            x_start,
        })
    }

    fn cells_in_strip(&self, j: i64) -> i64 {
        let dtheta = std::f64::consts::TAU / self.z as f64;
        (((j as f64 + 0.5) * dtheta).round() as i64).max(1)
    }

    /// Redistributes the particles at or behind `x_start` onto the sector's cells, keeps the
    /// others (and any farther than [`MAX_LATTICE_COORDINATE`] cells from the origin), and drops
    /// cells with |α| below `threshold` × the largest. Parallel and bitwise thread-count
    /// independent, as [`Lattice::remesh`].
    pub fn remesh(&self, p: &mut Particles, threshold: f64) -> RemeshReport {
        let tau = std::f64::consts::TAU;
        let dtheta = tau / self.z as f64;
        let e2 = self.axis.cross(&self.e1);
        let h = self.h;
        let behind = |x: Vec3| (x - self.origin).dot(&self.axis) >= self.x_start;
        let stencil = |s: f64| {
            let base = s.floor() as i64 - 1;
            let w: [f64; 4] = std::array::from_fn(|k| m4prime(s - (base + k as i64) as f64));
            (base, w)
        };
        // Axial coordinate, radius, radial direction and angle in the sector of a position.
        let cylindrical = |x: Vec3| {
            let rel = x - self.origin;
            let a = rel.dot(&self.axis);
            let radial = rel - self.axis * a;
            let r = radial.norm();
            let (e_r, theta) = if r > 0.0 {
                let e_r = radial / r;
                (e_r, e_r.dot(&e2).atan2(e_r.dot(&self.e1)).rem_euclid(dtheta))
            } else {
                (self.e1, 0.0)
            };
            (a, r, e_r, theta)
        };
        // Axial cells ia..ia + 3, strips max(jr, 0)..max(jr + 3, 0), and (the tangential stencil
        // wraps) every cell of the outermost strip.
        let reach: Vec<Option<Reach>> =
            p.x.par_iter()
                .map(|&x| {
                    let (a, r, _, _) = cylindrical(x);
                    let on_lattice = (a / h).abs() < MAX_LATTICE_COORDINATE && r / h < MAX_LATTICE_COORDINATE;
                    (behind(x) && on_lattice).then(|| {
                        let (ia, jr) = (stencil(a / h - 0.5).0, stencil(r / h - 0.5).0);
                        let j_hi = (jr + 3).max(0);
                        Reach {
                            lo: [ia, jr.max(0), 0],
                            hi: [ia + 3, j_hi, self.cells_in_strip(j_hi) - 1],
                        }
                    })
                })
                .collect();
        let mut report = RemeshReport {
            redistributed: reach.iter().flatten().count(),
            ..RemeshReport::default()
        };
        let nodes = deposit(&reach, 64, &[0, 1], DENSE_NODES_PER_CONTRIBUTION, |i, sink| {
            if reach[i].is_none() {
                return;
            }
            let (a, r, e_r, theta) = cylindrical(p.x[i]);
            let e_t = self.axis.cross(&e_r);
            let al = p.alpha[i];
            let cyl = Vec3::new(al.dot(&self.axis), al.dot(&e_r), al.dot(&e_t));
            let (ia, wa) = stencil(a / h - 0.5);
            let (jr, wr) = stencil(r / h - 0.5);
            for (dj, wj) in wr.iter().enumerate() {
                let j = (jr + dj as i64).max(0);
                let n = self.cells_in_strip(j);
                let (kt, wt) = stencil(theta / (dtheta / n as f64) - 0.5);
                for (dk, wk) in wt.iter().enumerate() {
                    let k = (kt + dk as i64).rem_euclid(n);
                    for (di, wi) in wa.iter().enumerate() {
                        let w = wi * wj * wk;
                        if w != 0.0 {
                            sink.add([ia + di as i64, j, k], cyl * w);
                        }
                    }
                }
            }
        });
        keep_unreached(p, &reach);
        report.kept = p.len();
        let max = nodes.iter().map(|(_, a)| a.norm()).fold(0.0, f64::max);
        let (mut total, mut lost) = (0.0, 0.0);
        for ([i, j, k], cyl) in nodes {
            let m = cyl.norm();
            total += m;
            if m < threshold * max || m == 0.0 {
                report.dropped += 1;
                lost += m;
                continue;
            }
            let n = self.cells_in_strip(j);
            let dphi = dtheta / n as f64;
            let phi = (k as f64 + 0.5) * dphi;
            let e_r = self.e1 * phi.cos() + e2 * phi.sin();
            let e_t = self.axis.cross(&e_r);
            let r = (j as f64 + 0.5) * h;
            let x = self.origin + self.axis * ((i as f64 + 0.5) * h) + e_r * r;
            let alpha = self.axis * cyl.x + e_r * cyl.y + e_t * cyl.z;
            p.push(x, alpha, h * h * r * dphi);
            report.created += 1;
        }
        report.dropped_fraction = if total > 0.0 { lost / total } else { 0.0 };
        report
    }
}
