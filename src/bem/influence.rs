//! Influences of constant-strength flat panels (DESIGN §5.2; Hess & Smith 1967, Newman 1986,
//! Katz & Plotkin 2001 §10.4). For a panel S with unit normal n (into the fluid) and a point P at
//! height z = n·(P − c) above it, with the edges k from vertex k to k + 1 of length l_k, vertex
//! distances r_k, r_(k+1), and outward in-plane edge normals ν_k:
//!
//! * L_k = ∫_edge dl/r = ln((r_k + r_(k+1) + l_k)/(r_k + r_(k+1) − l_k));
//! * Ω = ∫_S n·(P − Q)/|P − Q|³ dS, the solid angle signed with z (Van Oosterom & Strackee 1983,
//!   summed over the triangles of a fan), which jumps by 4π across S;
//! * I = ∫_S dS/r = Σ_k d_k L_k − z Ω, d_k = ν_k·(Q_k − P): the distance of P's projection to the
//!   edge line, positive inside;
//! * ∇_P I = −Σ_k ν_k L_k − Ω n.
//!
//! A source sheet of density σ has potential φ = −σ I/(4π) (a point source of flux s gives −s/(4πr))
//! and velocity −σ ∇I/(4π); a doublet sheet μ = φ⁺ − φ⁻ has potential φ = μ Ω/(4π) (φ → ±μ/2 on the
//! two faces) and the velocity of a vortex ring of circulation μ along its edges, clockwise seen
//! from the + side (DESIGN §3), evaluated as the gradient of μΩ/4π in closed form:
//! ∇Ω = −Σ_k (R_k × R_(k+1))(r_k + r_(k+1)) / (r_k r_(k+1) (r_k r_(k+1) + R_k·R_(k+1))) with
//! R_k = P − Q_k over the counter-clockwise edges (the Biot–Savart segment law; the sign is
//! checked against finite differences of Ω in the tests).
//! Beyond `far` panel diameters the panel is replaced by a point source and a point doublet at its
//! centroid (relative error O((D/r)²)).

use crate::geometry::mesh::{Panel, Vec3};

/// 1/(4π).
const INV_4PI: f64 = 0.25 / std::f64::consts::PI;

/// Influence of one panel at one point: potentials and velocities per unit strength.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Influence {
    /// Potential of a unit source density.
    pub source_phi: f64,
    /// Potential of a unit doublet μ = 1.
    pub doublet_phi: f64,
    /// Velocity of a unit source density.
    pub source_u: Vec3,
    /// Velocity of a unit doublet.
    pub doublet_u: Vec3,
}

/// Which side of a panel a point on it (z = 0, inside the polygon) is taken on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The fluid side (+n).
    Outer,
    /// The body side (−n): the collocation of the internal Dirichlet condition.
    Inner,
}

/// Panels farther than this many diameters from a point act as point singularities.
pub const DEFAULT_FAR: f64 = 6.0;

/// The influence of `panel` at `p`. `side` decides the sign of the solid angle for points in the
/// panel's plane (|z| below 1e-12 of the diameter), where Ω is ±2π inside the polygon; velocities
/// are those of the chosen side's limit (the source's normal velocity is ∓1/2 there).
pub fn influence(panel: &Panel, p: Vec3, side: Side, far: f64) -> Influence {
    let rel = p - panel.centroid;
    let dist = rel.norm();
    if dist > far * panel.diameter {
        let r3 = dist * dist * dist;
        let a = panel.area;
        let n = panel.normal;
        let nr = n.dot(&rel);
        return Influence {
            source_phi: -INV_4PI * a / dist,
            doublet_phi: INV_4PI * a * nr / r3,
            source_u: rel * (INV_4PI * a / r3),
            doublet_u: (n * r3 - rel * (3.0 * nr * dist)) * (INV_4PI * a / (r3 * r3)),
        };
    }
    let n = panel.normal;
    let z_raw = n.dot(&rel);
    let in_plane = z_raw.abs() <= 1e-12 * panel.diameter;
    let z = if in_plane { 0.0 } else { z_raw };
    // Vertex vectors R_k = P − Q_k (with P moved onto the plane when it is in it).
    let pp = if in_plane { p - n * z_raw } else { p };
    let r: [Vec3; 4] = panel.vertices.map(|q| pp - q);
    let rn: [f64; 4] = r.map(|v| v.norm());
    let mut sum_dl = 0.0;
    let mut grad_edges = Vec3::zeros();
    let mut grad_omega = Vec3::zeros();
    for k in 0..4 {
        let k1 = (k + 1) % 4;
        let edge = panel.vertices[k1] - panel.vertices[k];
        let l = edge.norm();
        if l <= 1e-14 * panel.diameter {
            continue; // a collapsed edge (triangle)
        }
        let nu = edge.cross(&n) / l; // outward in-plane normal for a counter-clockwise polygon
        let (a, b) = (rn[k], rn[k1]);
        let denominator = a + b - l;
        let big_l = if denominator > 1e-300 {
            ((a + b + l) / denominator).ln()
        } else {
            0.0
        };
        let d = nu.dot(&(panel.vertices[k] - pp));
        sum_dl += d * big_l;
        grad_edges += nu * big_l;
        // Biot–Savart segment: ∇Ω contribution of edge k.
        let cross = r[k].cross(&r[k1]);
        let den = a * b * (a * b + r[k].dot(&r[k1]));
        if den.abs() > 1e-300 && cross.norm_squared() > 1e-28 * (a * b).powi(2) {
            grad_omega += cross * ((a + b) / den);
        }
    }
    let omega = solid_angle(panel, pp, &r, &rn, in_plane, side);
    let integral = sum_dl - z * omega;
    let grad_integral = -grad_edges - n * omega;
    Influence {
        source_phi: -INV_4PI * integral,
        doublet_phi: INV_4PI * omega,
        source_u: grad_integral * (-INV_4PI),
        doublet_u: grad_omega * (-INV_4PI),
    }
}

/// The potential of a unit doublet on `panel` at `p`: [`influence`]'s `doublet_phi`, bit for bit,
/// without the source and the velocities (no logarithms, no edge sums). The wake's part of the
/// system needs only this.
pub fn doublet_potential(panel: &Panel, p: Vec3, side: Side, far: f64) -> f64 {
    let rel = p - panel.centroid;
    let dist = rel.norm();
    if dist > far * panel.diameter {
        let r3 = dist * dist * dist;
        return INV_4PI * panel.area * panel.normal.dot(&rel) / r3;
    }
    let n = panel.normal;
    let z_raw = n.dot(&rel);
    let in_plane = z_raw.abs() <= 1e-12 * panel.diameter;
    let pp = if in_plane { p - n * z_raw } else { p };
    let r: [Vec3; 4] = panel.vertices.map(|q| pp - q);
    let rn: [f64; 4] = r.map(|v| v.norm());
    INV_4PI * solid_angle(panel, pp, &r, &rn, in_plane, side)
}

/// The solid angle Ω the panel subtends at `pp` (on the plane when `in_plane`), from the vertex
/// vectors `r` = pp − Q_k and their lengths `rn`: by the triangles (0, k, k + 1) of the fan
/// (Van Oosterom & Strackee 1983), ±2π inside the polygon in its plane by `side`, 0 outside.
fn solid_angle(panel: &Panel, pp: Vec3, r: &[Vec3; 4], rn: &[f64; 4], in_plane: bool, side: Side) -> f64 {
    if !in_plane {
        let mut omega = 0.0;
        for k in 1..3 {
            let (r1, r2, r3) = (r[0], r[k], r[k + 1]);
            let (a, b, c) = (rn[0], rn[k], rn[k + 1]);
            let numerator = r1.dot(&r2.cross(&r3));
            let denominator = a * b * c + r1.dot(&r2) * c + r1.dot(&r3) * b + r2.dot(&r3) * a;
            omega += 2.0 * numerator.atan2(denominator);
        }
        omega
    } else if inside_polygon(panel, pp) {
        match side {
            Side::Outer => std::f64::consts::TAU,
            Side::Inner => -std::f64::consts::TAU,
        }
    } else {
        0.0
    }
}

/// Whether a point in the panel's plane lies inside the polygon (strictly, by edge half-planes).
fn inside_polygon(panel: &Panel, p: Vec3) -> bool {
    (0..4).all(|k| {
        let k1 = (k + 1) % 4;
        let edge = panel.vertices[k1] - panel.vertices[k];
        edge.norm() <= 1e-14 * panel.diameter || edge.cross(&(p - panel.vertices[k])).dot(&panel.normal) > 0.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Panel {
        Panel::new([
            Vec3::new(-0.5, -0.4, 0.0),
            Vec3::new(0.6, -0.5, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(-0.4, 0.6, 0.0),
        ])
        .unwrap()
    }

    /// Gauss–Legendre rule on [−1, 1] (Golub–Welsch would do; 20 nodes by Newton iteration).
    fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| {
                let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
                let mut dp = 0.0;
                for _ in 0..100 {
                    let (mut p0, mut p1) = (1.0, x);
                    for k in 2..=n {
                        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                        p0 = p1;
                        p1 = p2;
                    }
                    dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                    let dx = p1 / dp;
                    x -= dx;
                    if dx.abs() < 1e-15 {
                        break;
                    }
                }
                (x, 2.0 / ((1.0 - x * x) * dp * dp))
            })
            .collect()
    }

    /// ∫_S f(Q) dS by a tensor Gauss rule on the bilinear map of the quadrilateral, subdivided
    /// `sub` × `sub` times (an independent evaluation of the integrals).
    fn quadrature(panel: &Panel, sub: usize, f: impl Fn(Vec3) -> Vec3) -> Vec3 {
        let rule = gauss_legendre(12);
        let v = &panel.vertices;
        let mut total = Vec3::zeros();
        for a in 0..sub {
            for b in 0..sub {
                for &(x, wx) in &rule {
                    for &(y, wy) in &rule {
                        let s = (a as f64 + 0.5 * (x + 1.0)) / sub as f64;
                        let t = (b as f64 + 0.5 * (y + 1.0)) / sub as f64;
                        let q = v[0] * ((1.0 - s) * (1.0 - t))
                            + v[1] * (s * (1.0 - t))
                            + v[2] * (s * t)
                            + v[3] * ((1.0 - s) * t);
                        let dqds = (v[1] - v[0]) * (1.0 - t) + (v[2] - v[3]) * t;
                        let dqdt = (v[3] - v[0]) * (1.0 - s) + (v[2] - v[1]) * s;
                        let jac = dqds.cross(&dqdt).norm() / (4.0 * (sub * sub) as f64);
                        total += f(q) * (wx * wy * jac);
                    }
                }
            }
        }
        total
    }

    fn by_quadrature(panel: &Panel, p: Vec3) -> Influence {
        let sub = 16;
        let n = panel.normal;
        let phi = quadrature(panel, sub, |q| {
            let r = p - q;
            let d = r.norm();
            Vec3::new(-INV_4PI / d, INV_4PI * n.dot(&r) / (d * d * d), 0.0)
        });
        let source_u = quadrature(panel, sub, |q| {
            let r = p - q;
            r * (INV_4PI / r.norm().powi(3))
        });
        let doublet_u = quadrature(panel, sub, |q| {
            let r = p - q;
            let d = r.norm();
            (n * (d * d) - r * (3.0 * n.dot(&r))) * (INV_4PI / d.powi(5))
        });
        Influence {
            source_phi: phi.x,
            doublet_phi: phi.y,
            source_u,
            doublet_u,
        }
    }

    #[test]
    fn exact_influences_match_quadrature() {
        let panel = square();
        // Points from 0.3 to 3 diameters away, above, below and beside the panel (16 × 16 × 144
        // Gauss points: the integrands are smooth there and the rule is good to ~1e-10).
        for p in [
            Vec3::new(0.1, 0.2, 0.4),
            Vec3::new(-0.3, 0.1, -0.5),
            Vec3::new(1.2, -0.8, 0.3),
            Vec3::new(0.0, 0.0, 2.5),
            Vec3::new(0.9, 0.9, -0.05),
        ] {
            let exact = influence(&panel, p, Side::Outer, f64::INFINITY);
            let quad = by_quadrature(&panel, p);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-8 * b.abs().max(1e-3);
            assert!(close(exact.source_phi, quad.source_phi), "{p:?}: {exact:?} vs {quad:?}");
            assert!(
                close(exact.doublet_phi, quad.doublet_phi),
                "{p:?}: {exact:?} vs {quad:?}"
            );
            assert!(
                (exact.source_u - quad.source_u).norm() <= 1e-8 * quad.source_u.norm().max(1e-3),
                "{p:?}"
            );
            assert!(
                (exact.doublet_u - quad.doublet_u).norm() <= 1e-8 * quad.doublet_u.norm().max(1e-3),
                "{p:?}"
            );
        }
    }

    #[test]
    fn doublet_potential_is_the_influence_s_bit_for_bit() {
        // The same operations on the same inputs: equal bits, near (exact) and far (point), above,
        // below, in the plane inside (both sides) and outside, and for a triangle.
        let tri = Panel::new([
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.1),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ])
        .unwrap();
        for panel in [square(), tri] {
            let c = panel.centroid;
            let points = [
                c + Vec3::new(0.1, -0.2, 0.3),
                c + Vec3::new(0.7, 0.4, -0.05),
                c + Vec3::new(-2.0, 1.0, 0.5),
                c + Vec3::new(30.0, -4.0, 9.0),
                c + panel.normal * 1e-3,
                c,
                c + (panel.vertices[1] - c) * 3.0,
            ];
            for (k, &x) in points.iter().enumerate() {
                for side in [Side::Outer, Side::Inner] {
                    for far in [DEFAULT_FAR, f64::INFINITY] {
                        let want = influence(&panel, x, side, far).doublet_phi;
                        let got = doublet_potential(&panel, x, side, far);
                        assert_eq!(got.to_bits(), want.to_bits(), "point {k}, {side:?}, far {far}");
                    }
                }
            }
        }
    }

    #[test]
    fn on_surface_limits() {
        let panel = square();
        let c = panel.centroid;
        let above = influence(&panel, c + panel.normal * 1e-9, Side::Outer, f64::INFINITY);
        let below = influence(&panel, c - panel.normal * 1e-9, Side::Inner, f64::INFINITY);
        let on_outer = influence(&panel, c, Side::Outer, f64::INFINITY);
        let on_inner = influence(&panel, c, Side::Inner, f64::INFINITY);
        // The doublet potential jumps by μ = 1: ±1/2 on the two faces; the source potential is
        // continuous; the source's normal velocity is ±1/2 (σ/2 on each side).
        assert!((on_outer.doublet_phi - 0.5).abs() < 1e-15 && (on_inner.doublet_phi + 0.5).abs() < 1e-15);
        assert!((above.doublet_phi - 0.5).abs() < 1e-8 && (below.doublet_phi + 0.5).abs() < 1e-8);
        assert!((on_outer.source_phi - above.source_phi).abs() < 1e-8);
        assert!((on_outer.source_u.dot(&panel.normal) - 0.5).abs() < 1e-12);
        assert!((on_inner.source_u.dot(&panel.normal) + 0.5).abs() < 1e-12);
        assert!((above.source_u - on_outer.source_u).norm() < 1e-7);
    }

    #[test]
    fn doublet_velocity_is_the_gradient_of_its_potential() {
        let panel = square();
        let h = 1e-5;
        for p in [Vec3::new(0.2, -0.1, 0.3), Vec3::new(1.5, 0.4, -0.7)] {
            let u = influence(&panel, p, Side::Outer, f64::INFINITY);
            for d in 0..3 {
                let mut e = Vec3::zeros();
                e[d] = h;
                let fd_mu = (influence(&panel, p + e, Side::Outer, f64::INFINITY).doublet_phi
                    - influence(&panel, p - e, Side::Outer, f64::INFINITY).doublet_phi)
                    / (2.0 * h);
                let fd_s = (influence(&panel, p + e, Side::Outer, f64::INFINITY).source_phi
                    - influence(&panel, p - e, Side::Outer, f64::INFINITY).source_phi)
                    / (2.0 * h);
                assert!(
                    (fd_mu - u.doublet_u[d]).abs() < 1e-7,
                    "{p:?} {d}: fd {fd_mu} vs {}",
                    u.doublet_u[d]
                );
                assert!((fd_s - u.source_u[d]).abs() < 1e-7, "{p:?} {d}");
            }
        }
    }

    #[test]
    fn far_field_approximation_is_close_beyond_six_diameters() {
        let panel = square();
        let d = panel.diameter;
        for dir in [Vec3::new(1.0, 0.3, 0.2), Vec3::new(-0.2, 0.1, 1.0)] {
            let p = panel.centroid + dir.normalize() * (6.01 * d);
            let far = influence(&panel, p, Side::Outer, DEFAULT_FAR);
            let near = influence(&panel, p, Side::Outer, f64::INFINITY);
            // The dropped quadrupole term is (D/r)² = 0.028 times a shape factor below 1/3 of the
            // leading term (measured 4e-4–1e-3 for φ, 1.3e-3–5.9e-3 for the velocities).
            assert!((far.source_phi / near.source_phi - 1.0).abs() < 1e-2);
            assert!((far.doublet_u - near.doublet_u).norm() < 1e-2 * near.doublet_u.norm());
            assert!((far.source_u - near.source_u).norm() < 1e-2 * near.source_u.norm());
        }
    }

    #[test]
    fn triangles_from_collapsed_edges() {
        let tri = Panel::new([
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.2, 0.0),
            Vec3::new(0.1, 0.9, 0.0),
        ])
        .unwrap();
        let p = Vec3::new(0.3, 0.4, 0.25);
        let exact = influence(&tri, p, Side::Outer, f64::INFINITY);
        let quad = by_quadrature(&tri, p);
        assert!((exact.source_phi - quad.source_phi).abs() < 1e-8 * quad.source_phi.abs());
        assert!((exact.doublet_phi - quad.doublet_phi).abs() < 1e-8 * quad.doublet_phi.abs());
        assert!((exact.doublet_u - quad.doublet_u).norm() < 1e-7 * quad.doublet_u.norm());
    }
}
