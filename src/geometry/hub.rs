//! The hub (DESIGN §5.1): a body of revolution about the shaft axis x with the blade root's
//! radius r_h, from a nose cap upstream (a tabulated profile, `pptc_vp1304_hubcap_openwater.csv`
//! for the PPTC) to a flat end some distance behind the blades (the open-water rig's shaft side),
//! meshed in the sector of one blade so that the other blades' sectors are its rotational images.
//!
//! The sector mesh conforms to the blade and its wake (no gaps, no overlaps, with the blade's
//! root cap left out):
//!
//! * **passage block**: between the root section's face (the pressure side, +θ) and the next
//!   blade's back, lines across the passage joining the face point and the next blade's back
//!   point at the same chordwise position (linear in x and θ on the cylinder), from the trailing
//!   edge to a cut near the leading edge where the face stops reaching further in θ (a thick
//!   root section's round nose bulges ahead of its nose–tail leading edge in x and θ, so lines
//!   across the nose itself would cross);
//! * **nose block**: from the cap's tip along axial lines (constant θ) to the passage's cut line
//!   and the next blade's nose between its back and face cuts (the cap profile's points, then
//!   the cylinder);
//! * **aft block**: from the trailing-edge line, lines that follow the wake's root line (a helix
//!   of the wake's root pitch on the cylinder) for `aft_revolutions` turns, then a flat disc.

use std::path::Path;

use crate::geometry::mesh::{Mesh, Vec3};
use crate::geometry::propeller::GeometryError;

/// A hub of the blade root's radius.
#[derive(Clone, Debug, PartialEq)]
pub struct Hub {
    /// The nose cap's profile (x, r) in the propeller frame (x downstream, m), from the cap's base
    /// to its tip (r = 0), x decreasing.
    pub nose: Vec<(f64, f64)>,
    /// Panels across one blade's sector.
    pub circumferential: usize,
    /// Panels along the cylinder between the nose cap's base and the root's leading edge.
    pub cylinder_panels: usize,
    /// The hub's length behind the trailing edge in turns of the wake's root line.
    pub aft_revolutions: f64,
}

impl Hub {
    /// The nose cap profile of a table with the columns `x_mm` (from the cap's base toward its
    /// tip) and `r_mm`, with the base at x = `base_x` (m, propeller frame; upstream is negative).
    ///
    /// # Errors
    /// [`GeometryError`] naming the file and the line.
    pub fn nose_from_table(path: &Path, base_x: f64) -> Result<Vec<(f64, f64)>, GeometryError> {
        Self::nose_from_scaled_table(path, base_x, 1.0)
    }

    /// [`Hub::nose_from_table`] of the geometrically similar cap whose lengths are `scale` times
    /// the table's (the blade table's [`crate::geometry::propeller::BladeTable::scale`], so that
    /// the cap keeps fitting the root); `base_x` is not scaled.
    ///
    /// # Errors
    /// As [`Hub::nose_from_table`].
    pub fn nose_from_scaled_table(path: &Path, base_x: f64, scale: f64) -> Result<Vec<(f64, f64)>, GeometryError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| GeometryError::Unreadable {
            path: name.clone(),
            source,
        })?;
        let format = |message: String| GeometryError::Format {
            path: name.clone(),
            message,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
        let (_, header) = lines.next().ok_or_else(|| format("no header row".into()))?;
        let columns: Vec<&str> = header.split(',').map(str::trim).collect();
        let (cx, cr) = match (
            columns.iter().position(|c| *c == "x_mm"),
            columns.iter().position(|c| *c == "r_mm"),
        ) {
            (Some(x), Some(r)) => (x, r),
            _ => {
                return Err(format(format!(
                    "needs the columns x_mm and r_mm (have: {})",
                    columns.join(", ")
                )));
            }
        };
        let mut nose = Vec::new();
        for (number, line) in lines {
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            let value = |c: usize| {
                cells
                    .get(c)
                    .and_then(|v| v.parse::<f64>().ok())
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format(format!("line {}: column `{}` is not a number", number + 1, columns[c])))
            };
            nose.push((base_x - 1e-3 * value(cx)? * scale, 1e-3 * value(cr)? * scale));
        }
        let ordered = nose.windows(2).all(|w| w[1].0 < w[0].0 && w[1].1 <= w[0].1);
        if nose.len() < 2 || !ordered || nose.iter().any(|p| p.1 < 0.0) {
            return Err(format(
                "the profile must run from the cap's base to its tip, x_mm increasing and r_mm ≥ 0 falling".into(),
            ));
        }
        Ok(nose)
    }

    /// The hub's panels in the sector of one blade of `blades`: `root` is the blade's root section
    /// ring ([`crate::geometry::propeller::Blade::section_ring`], on the cylinder r = r_h, face
    /// trailing edge → leading edge → back trailing edge) and the aft block follows the helix of
    /// pitch `root_pitch` from the trailing edge at the wake's `angles` up to `aft_revolutions`
    /// turns. Blocks in the order nose, passage, aft; normals into the fluid.
    pub fn sector_mesh(&self, root: &[Vec3], blades: usize, root_pitch: f64, angles: &[f64]) -> Mesh {
        use std::f64::consts::TAU;
        let m = self.circumferential.max(1);
        let sector = TAU / blades.max(1) as f64;
        let nc = root.len() - 1;
        let n_half = nc / 2;
        let r_h = root[0].y.hypot(root[0].z);
        let theta = |p: &Vec3| p.z.atan2(p.y);
        let at = |x: f64, r: f64, t: f64| Vec3::new(x, r * t.cos(), r * t.sin());
        // The cut of the root ring: from the leading edge along the face while θ grows (a thick
        // root section's round nose reaches further in θ, and its back further upstream, than
        // the nose–tail line's leading edge); the passage block lies behind the cut, the nose
        // block ahead of it, around the next blade's nose.
        let mut cut = n_half;
        while cut > 1 && theta(&root[cut - 1]) > theta(&root[cut]) {
            cut -= 1;
        }
        let rotate = |p: &Vec3| {
            let (s, c) = sector.sin_cos();
            Vec3::new(p.x, c * p.y - s * p.z, s * p.y + c * p.z)
        };
        // Passage: face point i (TE → cut) to the next blade's back point at the same chordwise
        // position (index nc − i, rotated by one sector).
        let passage: Vec<Vec<Vec3>> = (0..=m)
            .map(|c| {
                let t = c as f64 / m as f64;
                (0..=cut)
                    .map(|i| {
                        let (f, b) = (root[i], rotate(&root[nc - i]));
                        let (tf, mut tb) = (theta(&f), theta(&b));
                        while tb < tf {
                            tb += TAU;
                        }
                        at(f.x + t * (b.x - f.x), r_h, tf + t * (tb - tf))
                    })
                    .collect()
            })
            .collect();
        // Nose: its downstream edge is the passage's cut line, then the next blade's nose from
        // its back to its face cut; from each of those points an axial line upstream (constant
        // θ) to the cylinder's stations and the cap.
        let mut edge: Vec<Vec3> = passage.iter().map(|column| column[cut]).collect();
        edge.extend((cut..nc - cut).rev().skip(1).map(|k| rotate(&root[k])));
        let mut unwrapped = Vec::with_capacity(edge.len());
        for p in &edge {
            let mut t = theta(p);
            if let Some(&last) = unwrapped.last() {
                while t < last - std::f64::consts::PI {
                    t += TAU;
                }
                while t > last + std::f64::consts::PI {
                    t -= TAU;
                }
            }
            unwrapped.push(t);
        }
        let x_front = edge.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
        let base = self.nose[0].0;
        let n_cyl = self.cylinder_panels.max(1);
        let gap = (x_front - base).max(0.0);
        // Stations from the tip of the cap to just ahead of the edge.
        let mut stations: Vec<(f64, f64)> = self.nose.iter().rev().copied().collect();
        for k in 1..=n_cyl {
            let s = k as f64 / (n_cyl as f64 + 0.5);
            stations.push((base + s * gap, r_h));
        }
        let nose: Vec<Vec<Vec3>> = edge
            .iter()
            .zip(&unwrapped)
            .map(|(p, &t)| {
                let mut column: Vec<Vec3> = stations.iter().map(|&(x, r)| at(x, r, t)).collect();
                column.push(*p);
                column
            })
            .collect();
        // Aft: the trailing-edge line (the passage's first row) carried along the root helix,
        // then a disc at the end.
        let total = TAU * self.aft_revolutions;
        let aft_angles: Vec<f64> = angles.iter().copied().take_while(|&a| a <= total + 1e-12).collect();
        let aft: Vec<Vec<Vec3>> = (0..=m)
            .map(|c| {
                let p = passage[c][0];
                let t0 = theta(&p);
                let mut column: Vec<Vec3> = aft_angles
                    .iter()
                    .map(|&a| at(p.x + root_pitch * a / TAU, r_h, t0 - a))
                    .collect();
                let (x_end, a_end) = (
                    p.x + root_pitch * aft_angles[aft_angles.len() - 1] / TAU,
                    aft_angles[aft_angles.len() - 1],
                );
                column.push(at(x_end, 0.5 * r_h, t0 - a_end));
                column.push(at(x_end, 0.0, t0 - a_end));
                column
            })
            .collect();
        let blocks: Vec<Mesh> = [nose, passage, aft]
            .iter()
            .map(|points| {
                let mut mesh = Mesh::from_grid(points, false);
                // Normals away from the axis (probe a panel in the middle of the block).
                let k = mesh.len() / 2;
                let p = &mesh.panels[k];
                let radial = Vec3::new(0.0, p.centroid.y, p.centroid.z);
                if p.normal.dot(&radial) < 0.0 {
                    mesh.flip_orientation();
                }
                mesh
            })
            .collect();
        Mesh::join(&blocks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bem::influence::{Side, influence};
    use crate::geometry::propeller::test_support::{pptc, pptc_blade};
    use vortex_fmm::Images;

    /// Σ Ω/4π over every panel of the five blades and their hub sectors at `x`: −1 inside the
    /// body (its normals point into the fluid), 0 outside, when the surface is closed.
    fn solid_angle_sum(mesh: &Mesh, x: Vec3) -> f64 {
        let images = Images::rotational(5, Vec3::x(), Vec3::zeros()).unwrap();
        images
            .transforms()
            .iter()
            .flat_map(|t| mesh.panels.iter().map(move |p| crate::bem::solve::transformed(p, t)))
            .map(|p| influence(&p, x, Side::Outer, f64::INFINITY).doublet_phi)
            .sum()
    }

    #[test]
    fn blades_and_hub_sectors_close_the_body() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data");
        let table = pptc();
        let blade = pptc_blade(&table);
        let hub = Hub {
            nose: Hub::nose_from_table(&path.join("pptc_vp1304_hubcap_openwater.csv"), -0.025).unwrap(),
            circumferential: 6,
            cylinder_panels: 3,
            aft_revolutions: 1.0,
        };
        let (n_half, n_radial) = (12, 8);
        let angles: Vec<f64> = (0..=80).map(|k| k as f64 * 0.1).collect();
        let mesh = Mesh::join(&[
            blade.mesh_with_root_cap(n_half, n_radial, false),
            hub.sector_mesh(&blade.section_ring(0.3, n_half), 5, 0.3, &angles),
        ]);
        // Points inside the hub (on the axis), inside the blade (mid-chord, mid-thickness at
        // 0.6 R: the camber line) and in the fluid (mid-passage, ahead of the cap, behind the
        // hub's end). A gap or an overlap between the blocks would show as a jump of a fraction
        // of the panels' solid angles; the mean-plane projection of the warped panels leaves
        // gaps of order 1e-3 of the total (measured: at most 7e-4).
        let inside = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(-0.1, 0.0, 0.0),
            Vec3::new(0.2, 0.01, 0.0),
            blade.surface_point(0.6, 0.5, 0.0, 1.0),
        ];
        for x in inside {
            let s = solid_angle_sum(&mesh, x);
            assert!((s + 1.0).abs() < 2e-3, "inside {x:?}: {s}");
        }
        let mid = blade.surface_point(0.6, 0.5, 0.0, 1.0);
        let (r, t) = (mid.y.hypot(mid.z), mid.z.atan2(mid.y) + 0.2 * std::f64::consts::PI);
        let outside = [
            Vec3::new(mid.x, r * t.cos(), r * t.sin()),
            Vec3::new(-0.2, 0.0, 0.0),
            Vec3::new(0.4, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 0.2),
        ];
        for x in outside {
            let s = solid_angle_sum(&mesh, x);
            assert!(s.abs() < 2e-3, "outside {x:?}: {s}");
        }
    }

    /// With the blade scaled to another diameter, its nose cap follows (its base stays put).
    #[test]
    fn a_scaled_cap_scales_its_profile() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data/pptc_vp1304_hubcap_openwater.csv");
        let cap = Hub::nose_from_table(&path, -0.025).unwrap();
        let half = Hub::nose_from_scaled_table(&path, -0.025, 0.5).unwrap();
        for (a, b) in cap.iter().zip(&half) {
            assert!((b.1 - 0.5 * a.1).abs() < 1e-15 && (b.0 + 0.025 - 0.5 * (a.0 + 0.025)).abs() < 1e-15);
        }
    }

    #[test]
    fn nose_tables_are_checked() {
        let dir = std::env::temp_dir().join(format!("propwake-hub-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("cap.csv");
        std::fs::write(&bad, "x_mm,r_mm\n0,30\n10,35\n").unwrap();
        let err = Hub::nose_from_table(&bad, 0.0).unwrap_err().to_string();
        assert!(err.contains("r_mm ≥ 0 falling"), "{err}");
        std::fs::write(&bad, "x,r\n0,30\n").unwrap();
        assert!(
            Hub::nose_from_table(&bad, 0.0)
                .unwrap_err()
                .to_string()
                .contains("x_mm and r_mm")
        );
        assert!(Hub::nose_from_table(&dir.join("missing.csv"), 0.0).is_err());
    }
}
