//! Panel-method runs of a case file (DESIGN §5.5–6): `propwake run` solves one operating point,
//! `propwake sweep` several advance ratios. Outputs in `out/<case>/`, each written atomically:
//!
//! * `summary.json`: the DESIGN §6 fields (`case, J, KT, KQ10, eta, steps, t_total_s,
//!   t_step_median_s, n_particles, n_panels, method`; a step is one solve of the alignment
//!   iteration), the pressure parts, the alignment history, the wake pitch and, when the case
//!   names an experiment, the measured K_T and 10K_Q at J (linear interpolation between measured
//!   points, none outside them) and the relative differences;
//! * `blade.vtk`: the key blade's panels (and its hub sector's) with K_p = (p − p∞)/(ρn²D²) and μ;
//! * `circulation.csv`: Γ and the aligned wake pitch by radius;
//! * for a sweep, `open_water.csv` (one row per J) and `open_water.png` (against the experiment),
//!   and `summary.json` with one entry per J.

use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::{Value, json};
use vortex_fmm::testing::median;

use crate::bem::BemError;
use crate::bem::openwater::{OpenWater, OpenWaterResult, open_water_with_hub};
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
    #[error("sweep: advance ratio {0} is invalid: give values J > 0, e.g. --j 0.6,0.8,1.0")]
    AdvanceRatio(f64),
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
    write_fields(&dir, case, j, &r)?;
    let json = point_json(case, j, &r);
    write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&json).unwrap_or_default().as_bytes(),
    )?;
    Ok(RunSummary { json, dir })
}

/// Solves the case at each advance ratio of `js` into `out_root/<case>/`, reporting each point
/// to `progress`.
///
/// # Errors
/// [`StudyError`]: an invalid J, the panel method's error, an output that cannot be written.
pub fn sweep(
    case: &BemCase,
    js: &[f64],
    out_root: &Path,
    mut progress: impl FnMut(&str),
) -> Result<RunSummary, StudyError> {
    if js.is_empty() {
        return Err(StudyError::AdvanceRatio(f64::NAN));
    }
    if let Some(&bad) = js.iter().find(|j| !(j.is_finite() && **j > 0.0)) {
        return Err(StudyError::AdvanceRatio(bad));
    }
    let start = Instant::now();
    let dir = out_root.join(&case.name);
    let mut points = Vec::new();
    let mut curve: Vec<OpenWaterPoint> = Vec::new();
    let mut csv =
        String::from("J,KT,KQ10,eta,KT_pressure,KQ10_pressure,KT_measured,KQ10_measured,dKT_rel,dKQ10_rel,t_s\n");
    for &j in js {
        let r = solve(case, j)?;
        let p = point_json(case, j, &r);
        let cell = |key: &str| p[key].as_f64().map_or(String::new(), |v| format!("{v:.6}"));
        let _ = writeln!(
            csv,
            "{j},{:.6},{:.6},{:.6},{:.6},{:.6},{},{},{},{},{:.3}",
            r.kt,
            10.0 * r.kq,
            r.eta,
            r.kt_pressure,
            10.0 * r.kq_pressure,
            cell("KT_measured"),
            cell("KQ10_measured"),
            cell("dKT_rel"),
            cell("dKQ10_rel"),
            r.t_s
        );
        progress(&format!(
            "J = {j}: KT {:.4}, 10KQ {:.4}, eta {:.4} ({:.1} s)",
            r.kt,
            10.0 * r.kq,
            r.eta,
            r.t_s
        ));
        curve.push((j, r.kt, 10.0 * r.kq, r.eta));
        if (j - case.open_water.j).abs() < 1e-12 {
            write_fields(&dir, case, j, &r)?;
        }
        points.push(p);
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

    #[test]
    fn measured_values_are_interpolated_inside_the_data_only() {
        let e = [(1.0, 0.4, 1.0), (0.6, 0.6, 1.4), (0.8, 0.5, 1.2)];
        let (kt, kq) = measured_at(&e, 0.7).unwrap();
        assert!((kt - 0.55).abs() < 1e-12 && (kq - 1.3).abs() < 1e-12);
        assert_eq!(measured_at(&e, 1.0), Some((0.4, 1.0)));
        assert!(measured_at(&e, 1.2).is_none() && measured_at(&e, 0.5).is_none());
    }
}
