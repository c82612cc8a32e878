//! Validation wings (DESIGN §7): a NACA 4-digit symmetric section (00tt, closed trailing edge) on a
//! rectangular or elliptic planform with a straight quarter-chord line, meshed around the section
//! (cosine spacing, lower trailing edge → leading edge → upper trailing edge) and across the span
//! (cosine spacing, refined at the tips). The elliptic planform's chord vanishes at the tips, which
//! closes the body with triangular panels.

use crate::bem::BemError;
use crate::bem::solve::Wake;
use crate::geometry::mesh::{Mesh, Vec3};

/// Planform shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Planform {
    /// Constant chord (open tips closed by flat caps are not modelled: use only for lift slopes
    /// where the tip flow matters little).
    Rectangular,
    /// c(y) = c₀ √(1 − (2y/b)²).
    Elliptic,
}

/// A wing to mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wing {
    /// Root chord c₀.
    pub root_chord: f64,
    /// Span b (tip to tip, along y).
    pub span: f64,
    /// Thickness ratio t/c of the NACA 00tt section.
    pub thickness: f64,
    /// Planform.
    pub planform: Planform,
}

impl Wing {
    /// An elliptic wing of aspect ratio `aspect` (b²/S with S = π b c₀/4) and root chord 1.
    pub fn elliptic(aspect: f64, thickness: f64) -> Self {
        Self {
            root_chord: 1.0,
            span: aspect * std::f64::consts::PI / 4.0,
            thickness,
            planform: Planform::Elliptic,
        }
    }

    /// Planform area S.
    pub fn area(&self) -> f64 {
        match self.planform {
            Planform::Rectangular => self.root_chord * self.span,
            Planform::Elliptic => std::f64::consts::PI * self.span * self.root_chord / 4.0,
        }
    }

    /// Aspect ratio b²/S.
    pub fn aspect_ratio(&self) -> f64 {
        self.span * self.span / self.area()
    }

    /// Chord at span station y.
    pub fn chord(&self, y: f64) -> f64 {
        match self.planform {
            Planform::Rectangular => self.root_chord,
            Planform::Elliptic => {
                let s = 2.0 * y / self.span;
                self.root_chord * (1.0 - s * s).max(0.0).sqrt()
            }
        }
    }

    /// The surface mesh: `2·n_half` panels around the section, `n_span` across. Returns the mesh;
    /// panel (0, j) is the lower trailing-edge panel and (2·n_half − 1, j) the upper one.
    pub fn mesh(&self, n_half: usize, n_span: usize) -> Mesh {
        use std::f64::consts::PI;
        let nc = 2 * n_half;
        let points: Vec<Vec<Vec3>> = (0..=nc)
            .map(|i| {
                let (xc, side) = if i <= n_half {
                    (0.5 * (1.0 + (PI * i as f64 / n_half as f64).cos()), -1.0)
                } else {
                    (0.5 * (1.0 - (PI * (i - n_half) as f64 / n_half as f64).cos()), 1.0)
                };
                (0..=n_span)
                    .map(|j| {
                        let y = -0.5 * self.span * (PI * j as f64 / n_span as f64).cos();
                        let c = self.chord(y);
                        let x_le = 0.25 * (self.root_chord - c);
                        Vec3::new(x_le + xc * c, y, side * c * naca_half_thickness(xc, self.thickness))
                    })
                    .collect()
            })
            .collect();
        let mut mesh = Mesh::from_grid(&points, false);
        // Orientation: outward normals (the upper mid-chord panels must point up).
        let mid = mesh.panel_at((nc * 3 / 4) as isize, (n_span / 2) as isize);
        if mid.is_some_and(|k| mesh.panels[k].normal.z < 0.0) {
            mesh.flip_orientation();
        }
        mesh
    }
}

impl Wing {
    /// The steady wake of [`Wing::mesh`]`(n_half, n_span)`: one strip per spanwise panel row from
    /// the trailing edge, `length` along `direction`, carrying μ(upper TE panel) − μ(lower TE panel).
    ///
    /// # Errors
    /// [`BemError::InvalidWake`] if `mesh` is not the wing's mesh of that size.
    pub fn wake(
        &self,
        mesh: &Mesh,
        n_half: usize,
        n_span: usize,
        direction: Vec3,
        length: f64,
    ) -> Result<Wake, BemError> {
        use std::f64::consts::PI;
        let te: Vec<Vec3> = (0..=n_span)
            .map(|j| {
                let y = -0.5 * self.span * (PI * j as f64 / n_span as f64).cos();
                let c = self.chord(y);
                Vec3::new(0.25 * (self.root_chord - c) + c, y, 0.0)
            })
            .collect();
        let panel = |i: usize, j: usize| {
            mesh.panel_at(i as isize, j as isize).ok_or(BemError::InvalidWake {
                what: "the wing's own mesh of this size (a trailing-edge panel is missing)",
                index: j,
            })
        };
        let upper = (0..n_span)
            .map(|j| panel(2 * n_half - 1, j))
            .collect::<Result<Vec<_>, _>>()?;
        let lower = (0..n_span).map(|j| panel(0, j)).collect::<Result<Vec<_>, _>>()?;
        Wake::trailing(mesh, &te, &upper, &lower, direction, length)
    }
}

/// Half thickness y_t/c of the NACA 00tt section at x/c, with the closed-trailing-edge coefficient
/// −0.1036 (Abbott & von Doenhoff 1959: −0.1015 leaves a 0.25 % thick trailing edge).
pub fn naca_half_thickness(x: f64, t: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    5.0 * t * (0.2969 * x.sqrt() - 0.1260 * x - 0.3516 * x * x + 0.2843 * x.powi(3) - 0.1036 * x.powi(4))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elliptic_wing_mesh_is_closed_with_the_right_planform() {
        let wing = Wing::elliptic(6.0, 0.12);
        assert!((wing.aspect_ratio() - 6.0).abs() < 1e-12);
        let m = wing.mesh(16, 24);
        let total: Vec3 = m.panels.iter().map(|p| p.normal * p.area).sum();
        assert!(total.norm() < 1e-12 * m.area(), "not closed: {total:?}");
        // Wetted area ≈ 2 S (1 + 0.7 t/c) for a thin section; within a few per cent.
        let ratio = m.area() / (2.0 * wing.area());
        assert!(ratio > 1.0 && ratio < 1.15, "{ratio}");
        assert!((naca_half_thickness(1.0, 0.12)).abs() < 1e-15);
        assert!((naca_half_thickness(0.3, 0.12) - 0.06).abs() < 2e-4);
    }
}
