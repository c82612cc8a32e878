//! Panel-method runs of a case file (DESIGN §5.5–6): `propwake run` solves one operating point,
//! `propwake sweep` several advance ratios. Outputs in `out/<case>/`, each written atomically,
//! and only once every point has been solved: a failed command leaves the folder as it was. The
//! folder holds one command's outputs: `run` removes a sweep's `open_water.*`, and a sweep that
//! does not include the case's own J removes a run's `blade.vtk` and `circulation.csv`.
//!
//! * `summary.json`: the DESIGN §6 fields (`case, J, KT, KQ10, eta, steps, t_total_s,
//!   t_step_median_s, n_particles, n_panels, method`; a step is one solve of the alignment
//!   iteration; `eta` is null where K_T ≤ 0 or K_Q ≤ 0), the pressure parts, the alignment
//!   history, the wake pitch, the diameter and the factor the geometry table's lengths were
//!   scaled by (`geometry_scale`, 1 at the table's own diameter), `warnings` (a coarse radial
//!   mesh, an undefined η) and, when the case names an experiment, the measured K_T and 10K_Q at J
//!   (linear interpolation between measured points, none outside them) and the relative
//!   differences;
//! * `blade.vtk`: the key blade's panels (and its hub sector's) with K_p = (p − p∞)/(ρn²D²) and μ;
//! * `circulation.csv`: Γ and the aligned wake pitch by radius;
//! * for a sweep, `open_water.csv` (one row per J) and `open_water.png` (against the experiment),
//!   and `summary.json` with one entry per J.

use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::{Value, json};
use vortex_fmm::testing::median;

use crate::bem::openwater::{
    MAX_ADVANCE_RATIO, OpenWater, OpenWaterResult, RECOMMENDED_RADIAL_PANELS, open_water_with_hub,
};
use crate::bem::{BemError, readable};
use crate::case::BemCase;
use crate::geometry::propeller::Blade;
use crate::geometry::section::Naca66a08;
use crate::output::plot::{self, OpenWaterPoint};
use crate::output::{RunSummary, vtk, write_atomic};

/// Why a panel-method run failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The panel method refused the input or failed.
    #[error("{0}")]
    Bem(#[from] BemError),
    /// An output could not be written.
    #[error("cannot write {path}: {message}")]
    Output {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// `sweep` got no advance ratio or a non-physical one.
    #[error(
        "sweep: advance ratio {} is invalid: give values 0 < J ≤ 5 (MAX_ADVANCE_RATIO), e.g. --j 0.6,0.8,1.0",
        readable(*.0)
    )]
    AdvanceRatio(f64),
    /// One point of a sweep failed (nothing was written).
    #[error("sweep: the point J = {} failed (no output written): {source}", readable(*j))]
    Point {
        /// The advance ratio.
        j: f64,
        /// The panel method's error.
        source: BemError,
    },
}

/// The files a run writes beside `summary.json`.
const RUN_FILES: [&str; 2] = ["blade.vtk", "circulation.csv"];

/// The files a sweep writes beside `summary.json` (and [`RUN_FILES`] when it includes the case's J).
const SWEEP_FILES: [&str; 2] = ["open_water.csv", "open_water.png"];

/// Removes the files `names` of `dir` that an earlier command left (a missing one is fine).
fn remove_stale(dir: &Path, names: &[&str]) -> Result<(), StudyError> {
    for name in names {
        let path = dir.join(name);
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(StudyError::Output {
                    message: e.to_string(),
                    path,
                });
            }
            _ => {}
        }
    }
    Ok(())
}

fn write(path: PathBuf, bytes: &[u8]) -> Result<(), StudyError> {
    write_atomic(&path, bytes).map_err(|e| StudyError::Output {
        message: e.to_string(),
        path,
    })
}

/// The measured (K_T, 10K_Q) at `j` by linear interpolation between the experiment's points
/// (None outside their range).
pub fn measured_at(experiment: &[(f64, f64, f64)], j: f64) -> Option<(f64, f64)> {
    let mut rows = experiment.to_vec();
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    rows.windows(2).find(|w| w[0].0 <= j && j <= w[1].0).map(|w| {
        let t = if w[1].0 > w[0].0 {
            (j - w[0].0) / (w[1].0 - w[0].0)
        } else {
            0.0
        };
        (w[0].1 + t * (w[1].1 - w[0].1), w[0].2 + t * (w[1].2 - w[0].2))
    })
}

fn solve(case: &BemCase, j: f64) -> Result<OpenWaterResult, BemError> {
    let blade = Blade {
        table: &case.table,
        section: &Naca66a08,
        rake_sign: case.rake_sign,
        tip: case.tip,
    };
    let ow = OpenWater { j, ..case.open_water };
    open_water_with_hub(&blade, case.n_half, case.n_radial, &ow, case.hub.as_ref())
}

/// What a reader of one point's results should know: a radial mesh coarser than
/// [`RECOMMENDED_RADIAL_PANELS`], an efficiency left undefined.
fn warnings(case: &BemCase, r: &OpenWaterResult) -> Vec<String> {
    let mut out = Vec::new();
    if case.n_radial < RECOMMENDED_RADIAL_PANELS {
        out.push(format!(
            "radial_panels = {} is coarse: on the PPTC, K_T is within 4 % of the 25-panel value only from \
             {RECOMMENDED_RADIAL_PANELS} radial panels (validation/README.md)",
            case.n_radial
        ));
    }
    if r.eta.is_none() {
        out.push(format!(
            "eta is undefined: K_T = {:.4} and K_Q = {:.4} must both be > 0 for an efficiency",
            r.kt, r.kq
        ));
    }
    out
}

/// The summary of one operating point (the DESIGN §6 fields and the panel method's own).
fn point_json(case: &BemCase, j: f64, r: &OpenWaterResult) -> Value {
    let diameter = 2.0 * case.table.radius;
    let measured = case.experiment.as_deref().and_then(|e| measured_at(e, j));
    json!({
        "case": case.name,
        "method": "bem",
        "J": j,
        "KT": r.kt,
        "KQ10": 10.0 * r.kq,
        "eta": r.eta,
        "warnings": warnings(case, r),
        "diameter_m": diameter,
        "geometry_scale": case.table.scale,
        "KT_pressure": r.kt_pressure,
        "KQ10_pressure": 10.0 * r.kq_pressure,
        "steps": r.kt_history.len(),
        "t_total_s": r.t_s,
        "t_step_median_s": median(&r.iteration_s),
        "n_particles": 0,
        "n_panels": r.n_panels,
        "n_wake_panels": r.n_wake_panels,
        "n_hub_panels": r.n_hub_panels,
        "hub": case.hub.is_some(),
        "blades": case.open_water.blades,
        "mesh": format!("{} chordwise × {} radial per blade (+ caps)", 2 * case.n_half, case.n_radial),
        "kt_history": r.kt_history,
        "wake_pitch_over_D": r.wake_pitch.iter().map(|p| p / diameter).collect::<Vec<_>>(),
        "KT_measured": measured.map(|m| m.0),
        "KQ10_measured": measured.map(|m| m.1),
        "dKT_rel": measured.map(|m| r.kt / m.0 - 1.0),
        "dKQ10_rel": measured.map(|m| 10.0 * r.kq / m.1 - 1.0),
    })
}

/// Writes `blade.vtk` and `circulation.csv` of one point into `dir`.
fn write_fields(dir: &Path, case: &BemCase, j: f64, r: &OpenWaterResult) -> Result<(), StudyError> {
    let title = format!(
        "propwake {} J = {j}: Kp = (p - p_inf)/(rho n^2 D^2), mu (m^2/s)",
        case.name
    );
    write(
        dir.join("blade.vtk"),
        vtk::panels(&r.mesh, &title, &[("Kp", &r.kp), ("mu", &r.mu)]).as_bytes(),
    )?;
    let mut csv = String::from("r_R,gamma_m2_s,wake_pitch_inner_line_over_D\n");
    for (s, (r_r, g)) in r.strip_r_r.iter().zip(&r.circulation).enumerate() {
        let _ = writeln!(
            csv,
            "{r_r:.6},{g:.8e},{:.6}",
            r.wake_pitch[s] / (2.0 * case.table.radius)
        );
    }
    write(dir.join("circulation.csv"), csv.as_bytes())
}

/// Solves the case's operating point into `out_root/<case>/`.
///
/// # Errors
/// [`StudyError`]: the panel method's error or an output that cannot be written.
pub fn run(case: &BemCase, out_root: &Path) -> Result<RunSummary, StudyError> {
    let dir = out_root.join(&case.name);
    let j = case.open_water.j;
    let r = solve(case, j)?;
    remove_stale(&dir, &SWEEP_FILES)?;
    write_fields(&dir, case, j, &r)?;
    let json = point_json(case, j, &r);
    write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&json).unwrap_or_default().as_bytes(),
    )?;
    Ok(RunSummary { json, dir })
}

/// Every point of a sweep: `solve_point` at each advance ratio of `js` (checked first), each
/// reported to `progress`; the first failure names its J.
fn solve_all(
    case: &BemCase,
    js: &[f64],
    mut progress: impl FnMut(&str),
    solve_point: impl Fn(&BemCase, f64) -> Result<OpenWaterResult, BemError>,
) -> Result<Vec<(f64, OpenWaterResult)>, StudyError> {
    if js.is_empty() {
        return Err(StudyError::AdvanceRatio(f64::NAN));
    }
    if let Some(&bad) = js.iter().find(|&&j| !(j > 0.0 && j <= MAX_ADVANCE_RATIO)) {
        return Err(StudyError::AdvanceRatio(bad));
    }
    let mut results = Vec::with_capacity(js.len());
    for &j in js {
        let r = solve_point(case, j).map_err(|source| StudyError::Point { j, source })?;
        progress(&format!(
            "J = {j}: KT {:.4}, 10KQ {:.4}, eta {} ({:.1} s)",
            r.kt,
            10.0 * r.kq,
            r.eta.map_or("undefined".to_string(), |eta| format!("{eta:.4}")),
            r.t_s
        ));
        results.push((j, r));
    }
    Ok(results)
}

/// Solves the case at each advance ratio of `js` into `out_root/<case>/`, reporting each point
/// to `progress`. Every point is solved before anything is written: a failing point leaves the
/// folder as it was.
///
/// # Errors
/// [`StudyError`]: an invalid J, the panel method's error, an output that cannot be written.
pub fn sweep(
    case: &BemCase,
    js: &[f64],
    out_root: &Path,
    progress: impl FnMut(&str),
) -> Result<RunSummary, StudyError> {
    sweep_with(case, js, out_root, progress, solve)
}

/// [`sweep`] with the points solved by `solve_point`.
fn sweep_with(
    case: &BemCase,
    js: &[f64],
    out_root: &Path,
    progress: impl FnMut(&str),
    solve_point: impl Fn(&BemCase, f64) -> Result<OpenWaterResult, BemError>,
) -> Result<RunSummary, StudyError> {
    let start = Instant::now();
    let results = solve_all(case, js, progress, solve_point)?;
    let dir = out_root.join(&case.name);
    let mut points = Vec::new();
    let mut curve: Vec<OpenWaterPoint> = Vec::new();
    let mut csv =
        String::from("J,KT,KQ10,eta,KT_pressure,KQ10_pressure,KT_measured,KQ10_measured,dKT_rel,dKQ10_rel,t_s\n");
    let mut wrote_fields = false;
    for (j, r) in &results {
        let j = *j;
        let p = point_json(case, j, r);
        let cell = |key: &str| p[key].as_f64().map_or(String::new(), |v| format!("{v:.6}"));
        let _ = writeln!(
            csv,
            "{j},{:.6},{:.6},{},{:.6},{:.6},{},{},{},{},{:.3}",
            r.kt,
            10.0 * r.kq,
            cell("eta"),
            r.kt_pressure,
            10.0 * r.kq_pressure,
            cell("KT_measured"),
            cell("KQ10_measured"),
            cell("dKT_rel"),
            cell("dKQ10_rel"),
            r.t_s
        );
        curve.push((j, r.kt, 10.0 * r.kq, r.eta.unwrap_or(f64::NAN)));
        if !wrote_fields && (j - case.open_water.j).abs() < 1e-12 {
            write_fields(&dir, case, j, r)?;
            wrote_fields = true;
        }
        points.push(p);
    }
    if !wrote_fields {
        remove_stale(&dir, &RUN_FILES)?;
    }
    write(dir.join("open_water.csv"), csv.as_bytes())?;
    let measured: Vec<OpenWaterPoint> = case
        .experiment
        .as_deref()
        .unwrap_or_default()
        .iter()
        .map(|&(j, kt, kq10)| (j, kt, kq10, j * kt / (std::f64::consts::TAU * kq10 / 10.0)))
        .collect();
    let png = dir.join("open_water.png");
    plot::open_water(
        &png,
        &format!("{}: panel method, {} blades", case.name, case.open_water.blades),
        &curve,
        &measured,
    )
    .map_err(|message| StudyError::Output {
        path: png.clone(),
        message,
    })?;
    let json = json!({
        "case": case.name,
        "method": "bem",
        "points": points,
        "t_total_s": start.elapsed().as_secs_f64(),
        "open_water_csv": dir.join("open_water.csv"),
        "open_water_png": png,
    });
    write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&json).unwrap_or_default().as_bytes(),
    )?;
    Ok(RunSummary { json, dir })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A coarse PPTC case (8 × 4 panels, half a turn of wake) in a fresh folder of the temp dir.
    fn coarse_case(name: &str) -> (BemCase, PathBuf) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = std::env::temp_dir().join(format!("propwake-study-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let text = std::fs::read_to_string(root.join("validation/cases/pptc_bem_j1.0.toml"))
            .unwrap()
            .replace("../data/", &format!("{}/", root.join("validation/data").display()))
            .replace("chordwise_panels = 60", "chordwise_panels = 8")
            .replace("radial_panels = 25", "radial_panels = 4")
            .replace("wake_revolutions = 3.0", "wake_revolutions = 0.5")
            .replace("wake_steps_per_revolution = 30", "wake_steps_per_revolution = 8")
            .replace("align_iterations = 4", "align_iterations = 0");
        let path = dir.join("case.toml");
        std::fs::write(&path, text).unwrap();
        (BemCase::load(&path).unwrap(), dir.join("out"))
    }

    /// Audit finding 6: a sweep whose second point failed had already written the first point's
    /// blade.vtk and circulation.csv beside the previous sweep's open_water.csv and
    /// summary.json. Every point is solved first; a failure names its J and leaves the folder
    /// as it was.
    #[test]
    fn a_failing_point_leaves_the_folder_as_it_was() {
        let (case, out) = coarse_case("all-or-nothing");
        let folder = out.join(&case.name);
        sweep(&case, &[0.8, 1.2], &out, |_| {}).unwrap();
        let before: Vec<(PathBuf, Vec<u8>)> = ["open_water.csv", "open_water.png", "summary.json"]
            .iter()
            .map(|f| (folder.join(f), std::fs::read(folder.join(f)).unwrap()))
            .collect();
        let failing = |case: &BemCase, j: f64| {
            if j > 1.1 {
                Err(BemError::Singular)
            } else {
                solve(case, j)
            }
        };
        let err = sweep_with(&case, &[1.0, 1.2], &out, |_| {}, failing).unwrap_err();
        assert!(
            matches!(err, StudyError::Point { j, .. } if (j - 1.2).abs() < 1e-15),
            "{err}"
        );
        assert!(err.to_string().contains("J = 1.2 failed"), "{err}");
        for (path, bytes) in &before {
            assert!(std::fs::read(path).unwrap() == *bytes, "{} changed", path.display());
        }
        assert!(!folder.join("blade.vtk").exists() && !folder.join("circulation.csv").exists());
        // A sweep through the case's J writes its fields; a later one without it removes them,
        // so that the folder never holds two commands' outputs.
        sweep(&case, &[1.0], &out, |_| {}).unwrap();
        assert!(folder.join("blade.vtk").exists());
        sweep(&case, &[0.8], &out, |_| {}).unwrap();
        assert!(!folder.join("blade.vtk").exists() && !folder.join("circulation.csv").exists());
        run(&case, &out).unwrap();
        assert!(!folder.join("open_water.csv").exists() && folder.join("blade.vtk").exists());
    }

    #[test]
    fn measured_values_are_interpolated_inside_the_data_only() {
        let e = [(1.0, 0.4, 1.0), (0.6, 0.6, 1.4), (0.8, 0.5, 1.2)];
        let (kt, kq) = measured_at(&e, 0.7).unwrap();
        assert!((kt - 0.55).abs() < 1e-12 && (kq - 1.3).abs() < 1e-12);
        assert_eq!(measured_at(&e, 1.0), Some((0.4, 1.0)));
        assert!(measured_at(&e, 1.2).is_none() && measured_at(&e, 0.5).is_none());
    }
}
