//! A particle-method run of a case file: build the scene, step it, check it, write its outputs.
//!
//! Outputs in `out/<case>/` (DESIGN §5.5–6), all written atomically: `summary.json` (the DESIGN §6
//! fields, with null propeller coefficients for a free-vortex case), `diagnostics.csv` (one row per
//! step, rewritten at every frame and at the end), and `particles_NNNNN.vtk` every `output_every`
//! steps. A blow-up stops the run with its message after writing what was computed up to there.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;
use vortex_fmm::Accuracy;

use crate::case::{LatticeKind, VpmCase};
use crate::output::{vtk, write_atomic};
use crate::vpm::diagnostics::{BlowUpGuard, Diagnostics};
use crate::vpm::error::VpmError;
use crate::vpm::{Particles, Rhs, Stepper};

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The particle method stopped (blow-up, refused step, engine error).
    #[error("{0}")]
    Vpm(#[from] VpmError),
    /// An output could not be written.
    #[error("cannot write {path}: {source}")]
    Output {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

pub use crate::output::RunSummary;

fn write(path: PathBuf, bytes: &[u8]) -> Result<(), RunError> {
    write_atomic(&path, bytes).map_err(|source| RunError::Output { path, source })
}

/// Runs `case`, writing into `out_root/<case name>/`; `progress` receives one line per frame.
pub fn run(case: &VpmCase, out_root: &Path, mut progress: impl FnMut(&str)) -> Result<RunSummary, RunError> {
    let dir = out_root.join(&case.name);
    let start = Instant::now();
    let mut p = Particles::new(case.sigma)?;
    for ring in &case.rings {
        ring.add_to(&mut p)?;
    }
    let mut rhs = Rhs::new(
        case.sigma,
        case.physics,
        Accuracy::Tolerance(case.fmm_tolerance),
        case.images.clone(),
    )?;
    let mut stepper = Stepper::new(case.scheme);
    stepper.relax = case.relax;
    let d0 = Diagnostics::of(&p, 0.0);
    let guard = BlowUpGuard::default();
    let mut csv = format!("step,{}\n", Diagnostics::CSV_HEADER);
    csv.push_str(&format!("0,{}\n", d0.csv_row()));
    let mut step_times = Vec::with_capacity(case.steps);
    let mut warnings = Vec::new();
    let mut remesh_log = Vec::new();
    let mut failure = None;
    let frame = |k: usize, p: &Particles, t: f64| {
        write(
            dir.join(format!("particles_{k:05}.vtk")),
            vtk::particles(p, t).as_bytes(),
        )
    };
    if case.output_every > 0 {
        frame(0, &p, 0.0)?;
    }
    for k in 1..=case.steps {
        let t_step = Instant::now();
        let result = stepper.step(&mut p, case.dt, &mut rhs, None).and_then(|report| {
            let d = Diagnostics::of(&p, stepper.t);
            guard.check(&d0, &d, &stepper.last_rates().dx)?;
            Ok((report, d))
        });
        step_times.push(t_step.elapsed().as_secs_f64());
        match result {
            Ok((report, mut d)) => {
                let (axis, origin) = case.axial_frame();
                let before = p.len();
                p.retain(|x, _, _| (x - origin).dot(&axis) <= case.delete_behind);
                let mut changed = p.len() < before;
                if let Some(r) = case.remesh
                    && k % r.every == 0
                {
                    let rep = match r.lattice {
                        LatticeKind::Cartesian(l) => {
                            l.remesh(&mut p, r.threshold, |x| (x - origin).dot(&axis) >= r.start)
                        }
                        LatticeKind::Sector(l) => l.remesh(&mut p, r.threshold),
                    };
                    remesh_log.push(
                        json!({"step": k, "redistributed": rep.redistributed, "created": rep.created,
                                           "dropped_fraction": rep.dropped_fraction}),
                    );
                    changed = true;
                }
                if changed {
                    d = Diagnostics::of(&p, stepper.t);
                }
                csv.push_str(&format!("{k},{}\n", d.csv_row()));
                for w in report.warnings {
                    progress(&format!("warning: {w}"));
                    warnings.push(w);
                }
                if case.output_every > 0 && k % case.output_every == 0 {
                    frame(k, &p, stepper.t)?;
                    write(dir.join("diagnostics.csv"), csv.as_bytes())?;
                    progress(&format!(
                        "step {k}/{}: t = {:.4} s, {} particles, max|α| = {:.3e}, {:.2} s/step",
                        case.steps,
                        stepper.t,
                        d.n,
                        d.max_alpha,
                        step_times.last().copied().unwrap_or(0.0)
                    ));
                }
            }
            Err(e) => {
                failure = Some(e);
                break;
            }
        }
    }
    write(dir.join("diagnostics.csv"), csv.as_bytes())?;
    let median = vortex_fmm::testing::median(&step_times);
    let d = Diagnostics::of(&p, stepper.t);
    let t = rhs.timing;
    let json = json!({
        "case": case.name, "method": "vpm", "J": null, "KT": null, "KQ10": null, "eta": null,
        "steps": step_times.len(), "t_total_s": start.elapsed().as_secs_f64(), "t_step_median_s": median,
        "n_particles": d.n, "n_panels": 0, "t_end_s": stepper.t, "dt_s": case.dt, "z_images": case.z,
        "sigma_m": case.sigma, "h_m": case.h, "fmm_tolerance": case.fmm_tolerance,
        "time_split_s": {"fmm": t.fmm_s, "pair_sums": t.pairs_s, "rhs_other": t.other_s},
        "diagnostics_start": {"total_alpha": d0.total_alpha.as_slice(), "linear_impulse": d0.linear_impulse.as_slice(),
                              "max_alpha": d0.max_alpha},
        "diagnostics_end": {"total_alpha": d.total_alpha.as_slice(), "linear_impulse": d.linear_impulse.as_slice(),
                            "angular_impulse": d.angular_impulse.as_slice(), "enstrophy": d.enstrophy, "max_alpha": d.max_alpha},
        "warnings": warnings, "stopped": failure.as_ref().map(|e| e.to_string()), "remeshes": remesh_log,
    });
    write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&json).unwrap_or_default().as_bytes(),
    )?;
    match failure {
        Some(e) => Err(e.into()),
        None => Ok(RunSummary { json, dir }),
    }
}
