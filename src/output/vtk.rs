//! Particles as legacy-VTK polydata (VTK file format 2.0, ASCII; "Legacy VTK file formats",
//! Kitware): one vertex per particle with the point data α (vector), |α| and |ω| = |α|/V, readable
//! by ParaView and VisIt without plug-ins.

use std::fmt::Write;

use crate::vpm::Particles;

/// The legacy-VTK text of `p` at time `t`.
pub fn particles(p: &Particles, t: f64) -> String {
    let n = p.len();
    let mut s = String::with_capacity(120 * n + 512);
    let _ = writeln!(s, "# vtk DataFile Version 2.0");
    let _ = writeln!(s, "propwake particles t = {t:e} sigma = {:e}", p.sigma);
    let _ = writeln!(s, "ASCII\nDATASET POLYDATA\nPOINTS {n} double");
    for x in &p.x {
        let _ = writeln!(s, "{:e} {:e} {:e}", x.x, x.y, x.z);
    }
    let _ = writeln!(s, "VERTICES {n} {}", 2 * n);
    for i in 0..n {
        let _ = writeln!(s, "1 {i}");
    }
    let _ = writeln!(s, "POINT_DATA {n}\nVECTORS alpha double");
    for a in &p.alpha {
        let _ = writeln!(s, "{:e} {:e} {:e}", a.x, a.y, a.z);
    }
    let _ = writeln!(s, "SCALARS alpha_magnitude double 1\nLOOKUP_TABLE default");
    for a in &p.alpha {
        let _ = writeln!(s, "{:e}", a.norm());
    }
    let _ = writeln!(s, "SCALARS omega_magnitude double 1\nLOOKUP_TABLE default");
    for (a, v) in p.alpha.iter().zip(&p.volume) {
        let _ = writeln!(s, "{:e}", a.norm() / v);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use vortex_fmm::Vec3;

    #[test]
    fn counts_and_sections_are_consistent() {
        let mut p = Particles::new(0.1).unwrap();
        p.push(Vec3::new(1.0, 2.0, 3.0), Vec3::new(0.0, 0.0, 2.0), 0.5);
        p.push(Vec3::zeros(), Vec3::new(3.0, 4.0, 0.0), 1.0);
        let text = particles(&p, 0.25);
        assert!(text.starts_with("# vtk DataFile Version 2.0\n"));
        for needle in [
            "POINTS 2 double",
            "VERTICES 2 4",
            "POINT_DATA 2",
            "VECTORS alpha double",
        ] {
            assert!(text.contains(needle), "{needle}");
        }
        // |α| = 2 and 5; |ω| = |α|/V = 4 and 5.
        let tail: Vec<&str> = text.lines().rev().take(2).collect();
        assert_eq!(tail, vec!["5e0", "4e0"]);
    }
}
