//! A propeller blade from a radial table (DESIGN §5.1): chord, pitch, skew, rake, thickness and
//! camber by r/R, sections on cylinders along the pitch helix.
//!
//! Frame: x is the shaft axis pointing downstream, the blade rotates with Ω = ω e_x (positive θ
//! from y toward z), the generator line of the blade is the +y axis. At radius r the section's
//! nose–tail line is the helix of pitch angle φ = atan(P/2πr): from the leading edge to the
//! trailing edge, x grows by s sin φ and the arc rθ falls by s cos φ (the leading edge leads in
//! rotation). The mid-chord point sits at θ_m = −θ_skew (positive skew toward the trailing edge,
//! against rotation) and x_m = x_rake + r θ_skew tan φ (the skew-induced rake of moving along
//! the helix). Thickness and camber are offset along the section normal toward the back (suction
//! side, facing upstream): b = −(cos φ e_x + sin φ e_θ).
//!
//! **Rake sign.** The PFF's rake column (−7.5 mm at 0.7R) is read as an axial offset positive
//! downstream ([`RakeSign::PffDownstream`]); the sources do not say which way it points, so the
//! other reading is selectable ([`RakeSign::PffUpstream`]) and its effect is to be measured.
//!
//! The blade is cut at `tip` (0.99 R as in the paper); the trailing edge is closed at the camber
//! line (the mesh's first and last chordwise points); the root section (at the hub radius) and
//! the tip section are closed by caps: a row of panels on the section's own cylinder between its
//! outline and its camber line.

use std::path::Path;

use crate::geometry::mesh::{Mesh, Vec3};
use crate::geometry::section::{Section, pchip};

/// The reading of the table's rake column.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RakeSign {
    /// Positive rake is downstream (+x).
    #[default]
    PffDownstream,
    /// Positive rake is upstream (−x).
    PffUpstream,
}

/// A problem with a propeller table.
#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    /// The file cannot be read.
    #[error("cannot read propeller table {path}: {source}")]
    Unreadable {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A column is missing or a value does not parse.
    #[error("propeller table {path}: {message}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong, naming the column and line.
        message: String,
    },
}

/// The radial distributions of one blade (all lengths in metres, angles in radians).
#[derive(Clone, Debug, PartialEq)]
pub struct BladeTable {
    /// Propeller radius R.
    pub radius: f64,
    /// The factor the table's lengths were multiplied by: D / D_table, the asked diameter over
    /// the tabulated propeller's (1 for the tabulated propeller itself).
    pub scale: f64,
    /// r/R of the stations (increasing).
    pub r_r: Vec<f64>,
    /// Chord c.
    pub chord: Vec<f64>,
    /// Pitch P.
    pub pitch: Vec<f64>,
    /// Skew angle of the mid-chord.
    pub skew: Vec<f64>,
    /// Rake x_rake as tabulated (sign by [`RakeSign`]).
    pub rake: Vec<f64>,
    /// Maximum thickness t.
    pub thickness: Vec<f64>,
    /// Maximum camber f.
    pub camber: Vec<f64>,
}

/// The largest thickness/chord ratio a station may have: beyond it the "section" is a strut, not
/// a blade section (propeller roots have t/c ≈ 0.2–0.3; the PPTC's is 0.30).
pub const MAX_THICKNESS_RATIO: f64 = 0.5;

/// The largest |camber|/chord ratio a station may have (propeller sections have f/c ≲ 0.05).
pub const MAX_CAMBER_RATIO: f64 = 0.25;

/// How far the stations' diameters 2 r_mm / r_R may differ from the outermost station's
/// (relative): the table prints r_mm to three decimals (≤ 2e-5 of the PPTC's radii), so a larger
/// difference is a table whose r_R and r_mm columns disagree.
const DIAMETER_AGREEMENT: f64 = 1e-3;

/// The columns [`BladeTable::load`] reads, in the order of a row's values.
const COLUMNS: [&str; 8] = [
    "r_R",
    "r_mm",
    "c_mm",
    "P_mm",
    "skew_deg_from_PFF",
    "rake_mm_PFF",
    "tmax_mm",
    "fmax_mm",
];

impl BladeTable {
    /// Reads a table in the columns of `pptc_vp1304_geometry.csv` (r_R, r_mm, c_mm, P_mm,
    /// skew_deg_from_PFF, rake_mm_PFF, tmax_mm, fmax_mm; `#` lines are comments) for a propeller
    /// of radius `radius` (m).
    ///
    /// The table describes one propeller of diameter D_table = 2 r_mm / r_R (taken at the
    /// outermost station, whose printed r_mm is the most precise; every station must agree to
    /// 0.1 %). A `radius` other than D_table / 2 gives the geometrically similar propeller: every
    /// tabulated length (chord, pitch, rake, thickness, camber) is multiplied by
    /// [`BladeTable::scale`] = 2 `radius` / D_table, angles and r/R are kept. At the tabulated
    /// diameter the scale is exactly 1 and the lengths are the table's.
    ///
    /// # Errors
    /// [`GeometryError`] naming the file, the column and the line or station: a missing column,
    /// a cell that is not a number, stations whose r/R do not increase, an r_mm column that
    /// disagrees with r_R, a chord or pitch ≤ 0, a thickness < 0, or a section thicker than
    /// [`MAX_THICKNESS_RATIO`] or more cambered than [`MAX_CAMBER_RATIO`] of its chord.
    pub fn load(path: &Path, radius: f64) -> Result<Self, GeometryError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| GeometryError::Unreadable {
            path: name.clone(),
            source,
        })?;
        Self::parse(&text, radius).map_err(|message| GeometryError::Format { path: name, message })
    }

    fn parse(text: &str, radius: f64) -> Result<Self, String> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(format!("the propeller radius must be a length > 0 (got {radius} m)"));
        }
        let (lines, rows) = read_rows(text)?;
        check_stations(&lines, &rows)?;
        let outer = rows[rows.len() - 1];
        let d_table_mm = 2.0 * outer[1] / outer[0];
        if let Some(k) = rows
            .iter()
            .position(|row| !((2.0 * row[1] / row[0] / d_table_mm - 1.0).abs() <= DIAMETER_AGREEMENT))
        {
            return Err(format!(
                "column `r_mm` = {} at station {} (line {}, r/R = {}) is not r/R times the radius \
                 {} mm of the outermost station: r_R and r_mm must describe one propeller",
                rows[k][1],
                k + 1,
                lines[k],
                rows[k][0],
                0.5 * d_table_mm
            ));
        }
        // 2R in mm over the table's diameter: exactly 1 at the tabulated diameter (both are the
        // same binary number), so the lengths below are then the table's bit for bit.
        let scale = 2.0 * radius * 1e3 / d_table_mm;
        let column = |c: usize, unit: f64| -> Vec<f64> { rows.iter().map(|row| row[c] * unit).collect() };
        let length = |c: usize| -> Vec<f64> { rows.iter().map(|row| row[c] * 1e-3 * scale).collect() };
        Ok(Self {
            radius,
            scale,
            r_r: column(0, 1.0),
            chord: length(2),
            pitch: length(3),
            skew: rows.iter().map(|row| row[4].to_radians()).collect(),
            rake: length(5),
            thickness: length(6),
            camber: length(7),
        })
    }

    /// A column interpolated at r/R (monotone cubic).
    fn at(&self, column: &[f64], r_r: f64) -> f64 {
        pchip(&self.r_r, column, r_r)
    }

    /// Expanded blade area ratio Z ∫ c dr / (π R²) between the first station and `tip` (r/R).
    pub fn expanded_area_ratio(&self, blades: usize, tip: f64) -> f64 {
        let n = 2000;
        let (a, b) = (self.r_r[0], tip);
        let h = (b - a) / n as f64;
        let integral: f64 = (0..=n)
            .map(|k| {
                let w = if k == 0 || k == n { 0.5 } else { 1.0 };
                w * self.at(&self.chord, a + h * k as f64)
            })
            .sum::<f64>()
            * h
            * self.radius;
        blades as f64 * integral / (std::f64::consts::PI * self.radius * self.radius)
    }
}

/// The header's [`COLUMNS`] and each data row's values in that order, with the row's line number
/// (from 1).
fn read_rows(text: &str) -> Result<(Vec<usize>, Vec<[f64; 8]>), String> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
    let (_, header) = lines.next().ok_or("no header row")?;
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut ids = [0; 8];
    for (id, name) in ids.iter_mut().zip(COLUMNS) {
        *id = columns
            .iter()
            .position(|c| *c == name)
            .ok_or(format!("missing column `{name}` (have: {})", columns.join(", ")))?;
    }
    let (mut numbers, mut rows) = (Vec::new(), Vec::new());
    for (number, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut row = [0.0; 8];
        for (value, &id) in row.iter_mut().zip(&ids) {
            let cell = cells.get(id).ok_or(format!("line {}: too few columns", number + 1))?;
            *value = cell.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or(format!(
                "line {}: column `{}` = `{cell}` is not a number",
                number + 1,
                columns[id]
            ))?;
        }
        numbers.push(number + 1);
        rows.push(row);
    }
    Ok((numbers, rows))
}

/// Checks the stations `rows` (read from the lines `lines`): r/R increasing in (0, 1], r_mm,
/// chord and pitch > 0, thickness ≥ 0, and thickness and camber within [`MAX_THICKNESS_RATIO`]
/// and [`MAX_CAMBER_RATIO`] of the chord.
fn check_stations(lines: &[usize], rows: &[[f64; 8]]) -> Result<(), String> {
    if rows.len() < 2 {
        return Err(format!("r_R must hold at least two stations (found {})", rows.len()));
    }
    if let Some(k) = (1..rows.len()).find(|&k| !(rows[k][0] > rows[k - 1][0])) {
        return Err(format!(
            "column `r_R` must increase down the table: station {} (line {}) has r/R = {} after {} \
             (line {})",
            k + 1,
            lines[k],
            rows[k][0],
            rows[k - 1][0],
            lines[k - 1]
        ));
    }
    let at = |k: usize| format!("station {}, line {}, r/R = {}", k + 1, lines[k], rows[k][0]);
    if let Some(k) = rows.iter().position(|row| !(row[0] > 0.0 && row[0] <= 1.0)) {
        return Err(format!("column `r_R` must lie in (0, 1] ({})", at(k)));
    }
    for (c, strictly) in [(1, true), (2, true), (3, true), (6, false)] {
        if let Some(k) = rows
            .iter()
            .position(|row| if strictly { !(row[c] > 0.0) } else { !(row[c] >= 0.0) })
        {
            let bound = if strictly { "> 0" } else { "≥ 0" };
            return Err(format!("column `{}` must be {bound} ({})", COLUMNS[c], at(k)));
        }
    }
    for (c, most, what) in [
        (6, MAX_THICKNESS_RATIO, "thickness/chord t/c"),
        (7, MAX_CAMBER_RATIO, "|camber|/chord f/c"),
    ] {
        if let Some(k) = rows.iter().position(|row| !(row[c].abs() / row[2] <= most)) {
            return Err(format!(
                "column `{}` = {} mm against `c_mm` = {} mm gives a {what} of {:.3} ({}): not a \
                 blade section (at most {most})",
                COLUMNS[c],
                rows[k][c],
                rows[k][2],
                rows[k][c].abs() / rows[k][2],
                at(k)
            ));
        }
    }
    Ok(())
}

/// The section's half thickness closed at the trailing edge: y_t(x) − y_t(1)·((x − ½)/½)² aft of
/// mid-chord, so that a finite trailing-edge thickness (NACA 66 (mod): 0.0333 t) tapers to zero
/// with the contour's slope continuous at mid-chord and the maximum (ahead of it) unchanged.
fn closed_half_thickness<S: Section>(section: &S, xc: f64, tc: f64) -> f64 {
    let ramp = ((xc - 0.5) / 0.5).clamp(0.0, 1.0);
    section.half_thickness(xc, tc) - section.half_thickness(1.0, tc) * ramp * ramp
}

/// Radii at which [`Blade::first_overlap`] looks for intersecting neighbours.
pub const OVERLAP_RADII: usize = 64;

/// Chordwise points at which [`Blade::first_overlap`] compares neighbouring sections.
pub const OVERLAP_CHORD_POINTS: usize = 200;

/// A blade to mesh.
#[derive(Clone, Copy, Debug)]
pub struct Blade<'a, S: Section> {
    /// The radial table.
    pub table: &'a BladeTable,
    /// The section family.
    pub section: &'a S,
    /// Reading of the rake column.
    pub rake_sign: RakeSign,
    /// Tip cut (r/R; 0.99 in the paper).
    pub tip: f64,
}

impl<S: Section> Blade<'_, S> {
    /// The point of the section at r/R = `r_r` at chordwise x/c = `xc` and offset `side` = ±1
    /// (+1 back, −1 face; 0 the camber line), with thickness scaled by `thickness_scale`.
    pub fn surface_point(&self, r_r: f64, xc: f64, side: f64, thickness_scale: f64) -> Vec3 {
        let t = self.table;
        let r = r_r * t.radius;
        let c = t.at(&t.chord, r_r);
        let p = t.at(&t.pitch, r_r);
        let skew = t.at(&t.skew, r_r);
        let rake = t.at(&t.rake, r_r)
            * match self.rake_sign {
                RakeSign::PffDownstream => 1.0,
                RakeSign::PffUpstream => -1.0,
            };
        let phi = (p / (std::f64::consts::TAU * r)).atan();
        let (s_phi, c_phi) = phi.sin_cos();
        let (tc, fc) = (t.at(&t.thickness, r_r) / c, t.at(&t.camber, r_r) / c);
        let offset =
            c * (self.section.camber(xc, fc) + side * thickness_scale * closed_half_thickness(self.section, xc, tc));
        let s = (xc - 0.5) * c; // from mid-chord toward the trailing edge
        // (x, rθ) of the point: the mid-chord, along the chord, then toward the back.
        let x = rake + r * skew * phi.tan() + s * s_phi - offset * c_phi;
        let arc = -r * skew - s * c_phi - offset * s_phi;
        let theta = arc / r;
        Vec3::new(x, r * theta.cos(), r * theta.sin())
    }

    /// The first r/R (from the root to the tip cut, at [`OVERLAP_RADII`] radii) where the blade
    /// and its neighbour in a propeller of `blades` blades intersect, if they do.
    ///
    /// On the cylinder of radius r unrolled into a plane, the neighbour (a turn 2π/Z ahead) is
    /// the same section moved by a = 2πr/Z along the rotation: a sin φ toward the face (normal to
    /// the nose–tail line of pitch angle φ) and s = a cos φ toward the leading edge. With y_c
    /// and y_t the camber and half thickness, the neighbour's back meets the blade's face where
    /// a sin φ < y_c(ξ + s) − y_c(ξ) + y_t(ξ + s) + y_t(ξ) for a chordwise ξ that both sections
    /// cover (ξ and ξ + s in [0, c]); checked at [`OVERLAP_CHORD_POINTS`] points.
    pub fn first_overlap(&self, blades: usize) -> Option<f64> {
        use std::f64::consts::TAU;
        let t = self.table;
        let (r_h, r_t) = (t.r_r[0], self.tip);
        (0..=OVERLAP_RADII)
            .map(|k| r_h + (r_t - r_h) * k as f64 / OVERLAP_RADII as f64)
            .find(|&r_r| {
                let r = r_r * t.radius;
                let c = t.at(&t.chord, r_r);
                let phi = (t.at(&t.pitch, r_r) / (TAU * r)).atan();
                let (tc, fc) = (t.at(&t.thickness, r_r) / c, t.at(&t.camber, r_r) / c);
                let a = TAU * r / blades as f64;
                let (gap, shift) = (a * phi.sin() / c, a * phi.cos() / c);
                let upper = |xc: f64| self.section.camber(xc, fc) + closed_half_thickness(self.section, xc, tc);
                let lower = |xc: f64| self.section.camber(xc, fc) - closed_half_thickness(self.section, xc, tc);
                shift < 1.0
                    && (0..=OVERLAP_CHORD_POINTS).any(|i| {
                        let xc = (1.0 - shift) * i as f64 / OVERLAP_CHORD_POINTS as f64;
                        upper(xc + shift) - gap > lower(xc)
                    })
            })
    }

    /// The points around the section at r/R = `r_r` as the mesh takes them: `2·n_half + 1` from the
    /// face trailing edge through the leading edge (index `n_half`) to the back trailing edge,
    /// cosine spacing, both trailing-edge points on the camber line (the NACA 66 (mod) table ends
    /// with a finite thickness 0.0333 t, which the closed half thickness tapers away: an open slit
    /// would break the internal Dirichlet condition and the wake must leave from one line).
    pub fn section_ring(&self, r_r: f64, n_half: usize) -> Vec<Vec3> {
        self.ring(r_r, n_half, 1.0)
    }

    fn ring(&self, r_r: f64, n_half: usize, thickness_scale: f64) -> Vec<Vec3> {
        use std::f64::consts::PI;
        let nc = 2 * n_half;
        (0..=nc)
            .map(|i| {
                let (xc, side) = if i <= n_half {
                    (0.5 * (1.0 + (PI * i as f64 / n_half as f64).cos()), -1.0)
                } else {
                    (0.5 * (1.0 - (PI * (i - n_half) as f64 / n_half as f64).cos()), 1.0)
                };
                let scale = if i == 0 || i == nc { 0.0 } else { thickness_scale };
                self.surface_point(r_r, xc, side, scale)
            })
            .collect()
    }

    /// The blade mesh: `2·n_half` panels around the section ([`Blade::section_ring`]), `n_radial`
    /// strips from the first station to the tip (spacing refined toward the tip,
    /// r = r_h + (r_t − r_h) sin(π j / 2 n)), plus one cap row at each end. Panel rows: j = 0 root
    /// cap, 1..=n_radial the blade, n_radial + 1 tip cap.
    pub fn mesh(&self, n_half: usize, n_radial: usize) -> Mesh {
        self.mesh_with_root_cap(n_half, n_radial, true)
    }

    /// [`Blade::mesh`], with the root cap left out when `root_cap` is false (a blade on a hub,
    /// whose root section lies on the hub's surface); the rows keep their numbers.
    pub fn mesh_with_root_cap(&self, n_half: usize, n_radial: usize, root_cap: bool) -> Mesh {
        use std::f64::consts::PI;
        let (r_h, r_t) = (self.table.r_r[0], self.tip);
        let radii: Vec<f64> = (0..=n_radial)
            .map(|j| r_h + (r_t - r_h) * (0.5 * PI * j as f64 / n_radial as f64).sin())
            .collect();
        let nc = 2 * n_half;
        let mut rows: Vec<Vec<Vec3>> = Vec::with_capacity(n_radial + 3);
        // Without the root cap its row of cells has zero area (from_grid skips them).
        rows.push(self.ring(radii[0], n_half, if root_cap { 0.0 } else { 1.0 }));
        rows.extend(radii.iter().map(|&r| self.section_ring(r, n_half)));
        rows.push(self.ring(r_t, n_half, 0.0));
        let points: Vec<Vec<Vec3>> = (0..=nc).map(|i| rows.iter().map(|row| row[i]).collect()).collect();
        let mut mesh = Mesh::from_grid(&points, false);
        // Outward normals: a back panel at mid-chord and mid-span faces upstream (−x).
        let probe = mesh.panel_at((nc * 3 / 4) as isize, (n_radial / 2 + 1) as isize);
        if probe.is_some_and(|k| mesh.panels[k].normal.x > 0.0) {
            mesh.flip_orientation();
        }
        mesh
    }
}

/// The PPTC table and blade of the repository's data, for tests across the crate.
#[cfg(test)]
pub(crate) mod test_support {
    use super::*;
    use crate::geometry::section::Naca66a08;

    /// The PPTC VP1304 table (R = 0.125 m).
    pub(crate) fn pptc() -> BladeTable {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data/pptc_vp1304_geometry.csv");
        BladeTable::load(&path, 0.125).expect("the PPTC table")
    }

    /// The PPTC blade as the paper meshes it: NACA 66 (mod) + a = 0.8, tip cut at 0.99 R.
    pub(crate) fn pptc_blade(t: &BladeTable) -> Blade<'_, Naca66a08> {
        Blade {
            table: t,
            section: &Naca66a08,
            rake_sign: RakeSign::PffDownstream,
            tip: 0.99,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::geometry::propeller::test_support::{pptc, pptc_blade};

    #[test]
    fn pptc_table_reads_and_gives_the_expanded_area_ratio() {
        let t = pptc();
        assert_eq!(t.r_r.len(), 12);
        assert!((t.chord[0] - 0.045).abs() < 1e-12 && (t.pitch[4] - 0.405).abs() < 1e-12);
        // The PFF header gives A_E/A_0 = 0.77896 for the whole blade (to r/R = 1): the monotone
        // cubic through the 12 chords integrates to it within 1 %.
        let ear = t.expanded_area_ratio(5, 1.0);
        assert!((ear / 0.77896 - 1.0).abs() < 0.01, "{ear}");
    }

    #[test]
    fn bad_tables_name_the_column_and_line() {
        let err = BladeTable::parse("r_R,r_mm,c_mm\n0.3,37.5,45\n", 0.125).unwrap_err();
        assert!(err.contains("missing column `P_mm`"), "{err}");
        let err = BladeTable::parse(
            &format!("{HEADER}\n0.3,37.5,45,350,1,0,13,0.7\n0.4,50,x,350,1,0,13,0.7\n"),
            0.125,
        )
        .unwrap_err();
        assert!(err.contains("line 3") && err.contains("c_mm"), "{err}");
        let err = BladeTable::parse(
            &format!("{HEADER}\n0.3,37.5,45,350,1,0,13,0.7\n0.4,50,-1,350,1,0,13,0.7\n"),
            0.125,
        )
        .unwrap_err();
        assert!(err.contains("`c_mm` must be > 0") && err.contains("station 2"), "{err}");
        assert!(BladeTable::load(Path::new("/nonexistent.csv"), 0.125).is_err());
    }

    const HEADER: &str = "r_R,r_mm,c_mm,P_mm,skew_deg_from_PFF,rake_mm_PFF,tmax_mm,fmax_mm";

    /// Audit finding 5: a repeated r/R was reported as "at least two increasing stations" in a
    /// table of twelve; the message names the row that does not increase.
    #[test]
    fn a_repeated_station_is_named() {
        let err = BladeTable::parse(
            &format!(
                "{HEADER}\n0.3,37.5,45,350,1,0,13,0.7\n0.4,50,50,350,1,0,12,0.7\n0.4,50,50,350,1,0,12,0.7\n\
                 1.0,125,25,300,1,0,1,0.2\n"
            ),
            0.125,
        )
        .unwrap_err();
        assert!(
            err.contains("`r_R` must increase") && err.contains("station 3 (line 4) has r/R = 0.4 after 0.4"),
            "{err}"
        );
        let one = BladeTable::parse(&format!("{HEADER}\n0.3,37.5,45,350,1,0,13,0.7\n"), 0.125).unwrap_err();
        assert!(one.contains("at least two stations (found 1)"), "{one}");
    }

    /// Audit finding 4: `tmax_mm = 1000` (t/c = 22) was meshed and gave K_T = −3519; a section
    /// thicker than half its chord, or cambered by more than a quarter, is refused with its
    /// column and station.
    #[test]
    fn sections_that_are_not_blade_sections_are_refused() {
        let table = |t: &str, f: &str| {
            BladeTable::parse(
                &format!("{HEADER}\n0.3,37.5,45,350,1,0,13,0.7\n1.0,125,25,300,1,0,{t},{f}\n"),
                0.125,
            )
        };
        let thick = table("1000", "0.2").unwrap_err();
        assert!(
            thick.contains("`tmax_mm` = 1000") && thick.contains("t/c of 40.000") && thick.contains("station 2"),
            "{thick}"
        );
        let cambered = table("1", "-10").unwrap_err();
        assert!(
            cambered.contains("`fmax_mm` = -10") && cambered.contains("f/c of 0.400"),
            "{cambered}"
        );
        // At the bounds themselves the table is accepted.
        assert!(table("12.5", "6.25").is_ok());
    }

    /// Audit finding 2: the table's lengths were read in absolute mm whatever `diameter_m` said
    /// (D = 0.1 m gave K_T 0.97). They scale by D / D_table, D_table = 2 r_mm / r_R: exactly 1
    /// at the table's own diameter (the lengths bit for bit the table's), 0.4 at D = 0.1 m.
    #[test]
    fn a_table_scales_to_the_asked_diameter() {
        let t = pptc();
        assert!(t.scale.to_bits() == 1f64.to_bits(), "{}", t.scale);
        assert!(t.chord[0].to_bits() == (45.0f64 * 1e-3).to_bits());
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data/pptc_vp1304_geometry.csv");
        let small = BladeTable::load(&path, 0.05).unwrap();
        assert!((small.scale - 0.4).abs() < 1e-15, "{}", small.scale);
        for (a, b) in [
            (&small.chord, &t.chord),
            (&small.pitch, &t.pitch),
            (&small.rake, &t.rake),
            (&small.thickness, &t.thickness),
            (&small.camber, &t.camber),
        ] {
            assert!(a.iter().zip(b).all(|(x, y)| (x - 0.4 * y).abs() <= 1e-15 * y.abs()));
        }
        assert!(small.r_r == t.r_r && small.skew == t.skew);
        let missing = BladeTable::parse(
            "r_R,c_mm,P_mm,skew_deg_from_PFF,rake_mm_PFF,tmax_mm,fmax_mm\n0.3,45,350,1,0,13,0.7\n",
            0.125,
        )
        .unwrap_err();
        assert!(missing.contains("missing column `r_mm`"), "{missing}");
        let disagreeing = BladeTable::parse(
            &format!("{HEADER}\n0.3,40,45,350,1,0,13,0.7\n1.0,125,25,300,1,0,1,0.2\n"),
            0.125,
        )
        .unwrap_err();
        assert!(
            disagreeing.contains("`r_mm` = 40 at station 1") && disagreeing.contains("125 mm"),
            "{disagreeing}"
        );
    }

    /// Audit finding 4: 40 blades (overlapping) gave K_T = −0.556. On the PPTC's root section
    /// (r = 37.5 mm, φ = 56°, t = 13.5 mm) neighbouring nose–tail lines lie 2πr sin φ / Z apart:
    /// 39 mm for Z = 5, 4.9 mm for Z = 40, well inside the section's thickness.
    #[test]
    fn crowded_blades_intersect() {
        let t = pptc();
        let blade = pptc_blade(&t);
        assert!(blade.first_overlap(5).is_none());
        let root = blade.first_overlap(40).unwrap();
        assert!((root - t.r_r[0]).abs() < 1e-12, "{root}");
        // More blades never clear what fewer blades do not.
        let first = (1..=40).find(|&z| blade.first_overlap(z).is_some()).unwrap();
        assert!((first..=40).all(|z| blade.first_overlap(z).is_some()), "{first}");
        assert!(first > 5 && first < 20, "{first}");
    }

    #[test]
    fn blade_geometry_follows_the_table() {
        let t = pptc();
        let blade = pptc_blade(&t);
        let r_r = 0.7;
        let r = r_r * t.radius;
        // Sections lie on their cylinder.
        for xc in [0.0, 0.3, 1.0] {
            for side in [-1.0, 1.0] {
                let p = blade.surface_point(r_r, xc, side, 1.0);
                assert!((p.y.hypot(p.z) - r).abs() < 1e-12);
            }
        }
        // The nose–tail line has the chord length and the pitch angle of the table.
        let le = blade.surface_point(r_r, 0.0, 0.0, 1.0);
        let te = blade.surface_point(r_r, 1.0, 0.0, 1.0);
        let arc = r * (te.z.atan2(te.y) - le.z.atan2(le.y));
        let chord = (te.x - le.x).hypot(arc);
        assert!((chord - t.at(&t.chord, r_r)).abs() < 1e-12, "{chord}");
        let pitch_angle = (te.x - le.x).atan2(-arc);
        let expected = (t.at(&t.pitch, r_r) / (std::f64::consts::TAU * r)).atan();
        assert!((pitch_angle - expected).abs() < 1e-12);
        // The maximum thickness, measured across the section at x/c = 0.45.
        let back = blade.surface_point(r_r, 0.45, 1.0, 1.0);
        let face = blade.surface_point(r_r, 0.45, -1.0, 1.0);
        let dx = back.x - face.x;
        let darc = r * (back.z.atan2(back.y) - face.z.atan2(face.y));
        assert!((dx.hypot(darc) - t.at(&t.thickness, r_r)).abs() < 1e-12);
    }

    #[test]
    fn blade_mesh_is_closed() {
        let t = pptc();
        let blade = pptc_blade(&t);
        let m = blade.mesh(30, 25);
        assert!(m.len() >= 60 * 25);
        // Caps close the blade: Σ n A vanishes up to the gaps that the mean-plane projection of
        // the warped (helicoidal) panels and the flat caps on the curved cylinders leave
        // (measured 2.1e-3 of the area at 60 × 25).
        let total: Vec3 = m.panels.iter().map(|p| p.normal * p.area).sum();
        assert!(total.norm() < 5e-3 * m.area(), "{} of {}", total.norm(), m.area());
        // The wetted area ≈ 2 × the blade's expanded area (thin sections).
        let expanded = t.expanded_area_ratio(1, 0.99) * std::f64::consts::PI * 0.125 * 0.125;
        let ratio = m.area() / (2.0 * expanded);
        assert!(ratio > 1.0 && ratio < 1.1, "{ratio}");
    }
}
