//! A particle-method run of a case file: build the scene, step it, check it, write its outputs.
//!
//! Outputs in `out/<case>/` (DESIGN §5.5–6), all written atomically: `summary.json` (the DESIGN §6
//! fields, with null propeller coefficients for a free-vortex case), `diagnostics.csv` (one row per
//! step, rewritten at every frame and at the end), and `particles_NNNNN.vtk` every `output_every`
//! steps, and `checkpoint.bin` ([`crate::output::checkpoint`]) at every frame and at the end, from
//! which [`resume`] continues (or extends a finished run to more `steps`). A blow-up stops the run
//! with its message after writing what was computed up to there, and the checkpoint of the state
//! before the failing step.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;
use vortex_fmm::Vec3;

use crate::case::{LatticeKind, VpmCase};
use crate::output::checkpoint::{self, Checkpoint, CheckpointError};
use crate::output::{Progress, vtk, write_atomic};
use crate::vpm::diagnostics::{BlowUpGuard, Diagnostics};
use crate::vpm::error::VpmError;
use crate::vpm::{Particles, Rhs, Stepper};

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The particle method stopped (blow-up, refused step, engine error).
    #[error("{0}")]
    Vpm(#[from] VpmError),
    /// A checkpoint could not be written, read or resumed.
    #[error("{0}")]
    Checkpoint(#[from] CheckpointError),
    /// The checkpoint is already at (or beyond) the case's last step.
    #[error(
        "nothing to resume: the checkpoint is at step {at} and the case has vpm.steps = {steps}; raise \
         vpm.steps to extend the run"
    )]
    NothingToResume {
        /// The checkpoint's step.
        at: usize,
        /// The case's steps.
        steps: usize,
    },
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

/// A redistribution that drops more than this fraction of Σ|α| is reported as a warning.
const DROPPED_WARNING: f64 = 0.01;

/// Reports `line` to `progress`.
fn say(progress: &mut impl FnMut(Progress<'_>), line: &str) {
    progress(Progress::Line(line));
}

fn write(path: PathBuf, bytes: &[u8]) -> Result<(), RunError> {
    write_atomic(&path, bytes).map_err(|source| RunError::Output { path, source })
}

/// Runs `case`, writing into `out_root/<case name>/`; `progress` receives each finished step and
/// a line per frame and per warning.
///
/// # Errors
/// [`RunError`]: the particle method stopped, or an output could not be written.
pub fn run(case: &VpmCase, out_root: &Path, progress: impl FnMut(Progress<'_>)) -> Result<RunSummary, RunError> {
    let mut p = Particles::new(case.sigma)?;
    for ring in &case.rings {
        ring.add_to(&mut p)?;
    }
    let d = Diagnostics::of(&p, 0.0);
    let state = State {
        p,
        step: 0,
        t: 0.0,
        csv: format!("step,{}\n0,{}\n", Diagnostics::CSV_HEADER, d.csv_row()),
        // Bounded: `steps` may be large (a run meant to be stopped and resumed).
        step_times: Vec::with_capacity(case.steps.min(1 << 16)),
        warnings: Vec::new(),
        remeshes: Vec::new(),
        time_split_s: [0.0; 3],
        elapsed_s: 0.0,
        dt_segments: Vec::new(),
    };
    let dir = out_root.join(&case.name);
    remove_stale_outputs(&dir)?;
    // Written now so that an output folder that cannot be written fails before the first step.
    write(dir.join("diagnostics.csv"), state.csv.as_bytes())?;
    if case.output_every > 0 {
        write(
            dir.join("particles_00000.vtk"),
            vtk::particles(&state.p, 0.0).as_bytes(),
        )?;
    }
    run_from(case, out_root, state, progress)
}

/// Removes what an earlier run of the case left in `dir` that this run may not overwrite: its VTK
/// frames (a shorter run, or one with another `output_every`, would leave valid-looking frames of
/// the old run beside its own), its summary and its checkpoint. Only the files a run writes are
/// touched.
fn remove_stale_outputs(dir: &Path) -> Result<(), RunError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(RunError::Output {
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let frame = name
            .strip_prefix("particles_")
            .and_then(|rest| rest.strip_suffix(".vtk"))
            .is_some_and(|digits| !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()));
        if frame || name == "summary.json" || name == "checkpoint.bin" {
            let path = entry.path();
            std::fs::remove_file(&path).map_err(|source| RunError::Output { path, source })?;
        }
    }
    Ok(())
}

/// Continues the run of `case` from the checkpoint in `out_root/<case name>/` up to the case's
/// `steps`, appending to the outputs of the run that wrote it (the summary covers the whole run).
///
/// # Errors
/// As [`run`], and [`RunError::Checkpoint`] for a missing, corrupt or foreign checkpoint,
/// [`RunError::NothingToResume`] when it is already at the last step.
pub fn resume(case: &VpmCase, out_root: &Path, progress: impl FnMut(Progress<'_>)) -> Result<RunSummary, RunError> {
    let c = Checkpoint::read_for(&checkpoint::path_in(&out_root.join(&case.name)), case)?;
    if c.step >= case.steps {
        return Err(RunError::NothingToResume {
            at: c.step,
            steps: case.steps,
        });
    }
    let mut p = Particles::new(c.sigma)?;
    for ((x, a), v) in c.x.iter().zip(&c.alpha).zip(&c.volume) {
        p.push(Vec3::from(*x), Vec3::from(*a), *v);
    }
    p.validate()?;
    let remeshes = serde_json::from_str(&c.remeshes).map_err(|e| CheckpointError::Corrupt {
        path: checkpoint::path_in(&out_root.join(&case.name)),
        message: format!("its redistribution log: {e}"),
    })?;
    let state = State {
        p,
        step: c.step,
        t: c.t,
        csv: c.csv,
        step_times: c.step_times,
        warnings: c.warnings,
        remeshes,
        time_split_s: c.time_split_s,
        elapsed_s: c.elapsed_s,
        dt_segments: c.dt_segments,
    };
    run_from(case, out_root, state, progress)
}

/// A run's state between steps: what a checkpoint holds.
struct State {
    p: Particles,
    step: usize,
    t: f64,
    csv: String,
    step_times: Vec<f64>,
    warnings: Vec<String>,
    remeshes: Vec<serde_json::Value>,
    time_split_s: [f64; 3],
    elapsed_s: f64,
    dt_segments: Vec<(usize, f64)>,
}

impl State {
    fn checkpoint(&self, case: &VpmCase) -> Checkpoint {
        let p = &self.p;
        Checkpoint {
            version: checkpoint::FORMAT_VERSION,
            fingerprint: checkpoint::fingerprint(case),
            step: self.step,
            t: self.t,
            sigma: p.sigma,
            x: p.x.iter().map(|x| [x.x, x.y, x.z]).collect(),
            alpha: p.alpha.iter().map(|a| [a.x, a.y, a.z]).collect(),
            volume: p.volume.clone(),
            csv: self.csv.clone(),
            step_times: self.step_times.clone(),
            warnings: self.warnings.clone(),
            remeshes: serde_json::Value::from(self.remeshes.clone()).to_string(),
            time_split_s: self.time_split_s,
            elapsed_s: self.elapsed_s,
            dt_segments: self.dt_segments.clone(),
        }
    }
}

/// The time loop from `state` to the case's last step, and the outputs.
fn run_from(
    case: &VpmCase,
    out_root: &Path,
    mut st: State,
    mut progress: impl FnMut(Progress<'_>),
) -> Result<RunSummary, RunError> {
    let dir = out_root.join(&case.name);
    let start = Instant::now();
    let mut rhs = Rhs::new(case.sigma, case.physics, case.accuracy(), case.images.clone())?;
    [rhs.timing.fmm_s, rhs.timing.pairs_s, rhs.timing.other_s] = st.time_split_s;
    let mut stepper = Stepper::new(case.scheme);
    stepper.relax = case.relax;
    stepper.t = st.t;
    // The blow-up guard and the summary compare with the scene's initial state.
    let mut p0 = Particles::new(case.sigma)?;
    for ring in &case.rings {
        ring.add_to(&mut p0)?;
    }
    let d0 = Diagnostics::of(&p0, 0.0);
    drop(p0);
    let guard = BlowUpGuard::default();
    let elapsed_before = st.elapsed_s;
    let save = |st: &mut State, rhs: &Rhs| {
        st.time_split_s = [rhs.timing.fmm_s, rhs.timing.pairs_s, rhs.timing.other_s];
        st.elapsed_s = elapsed_before + start.elapsed().as_secs_f64();
        st.checkpoint(case).write(&checkpoint::path_in(&dir))
    };
    let frame = |k: usize, p: &Particles, t: f64| {
        write(
            dir.join(format!("particles_{k:05}.vtk")),
            vtk::particles(p, t).as_bytes(),
        )
    };
    // A resumed run may use another dt_s from its next step on; a stretch that took no step
    // (its first step failed) is replaced.
    if st.step < case.steps && st.dt_segments.last().is_none_or(|s| s.1.to_bits() != case.dt.to_bits()) {
        if st.dt_segments.last().is_some_and(|s| s.0 > st.step) {
            st.dt_segments.pop();
        }
        st.dt_segments.push((st.step + 1, case.dt));
    }
    let mut failure = None;
    let (mut fmm_warned, mut dropped_warned) = (false, false);
    // The state before the step, for the checkpoint of a step that fails (the guard judges the
    // particles after a step, and a blown-up state is no place to resume from).
    let mut before_step = st.p.clone();
    for k in st.step + 1..=case.steps {
        before_step.clone_from(&st.p);
        let p = &mut st.p;
        let t_step = Instant::now();
        let result = stepper.step(p, case.dt, &mut rhs, None).and_then(|report| {
            let d = Diagnostics::of(p, stepper.t);
            guard.check(&d0, &d, &stepper.last_rates().dx)?;
            Ok((report, d))
        });
        let (report, mut d) = match result {
            Ok(r) => r,
            Err(e) => {
                std::mem::swap(&mut st.p, &mut before_step);
                // A smaller step helps a blow-up or a refused step, not an input the engine rejects.
                let hint = match e {
                    VpmError::BlowUp { .. } | VpmError::TimeStepTooLarge { .. } => " (resume with a smaller dt_s)",
                    _ => "",
                };
                say(
                    &mut progress,
                    &format!(
                        "step {k} failed; the state after step {} is in {}{hint}",
                        st.step,
                        checkpoint::path_in(&dir).display()
                    ),
                );
                failure = Some(e);
                break;
            }
        };
        st.step_times.push(t_step.elapsed().as_secs_f64());
        let (axis, origin) = case.axial_frame();
        let before = p.len();
        p.retain(|x, _, _| (x - origin).dot(&axis) <= case.delete_behind);
        let mut changed = p.len() < before;
        if p.is_empty() {
            failure = Some(VpmError::InvalidSetting {
                what: "delete_behind_m (every particle was deleted)",
                value: case.delete_behind,
                hint: "an axial coordinate behind the scene's particles",
            });
            std::mem::swap(&mut st.p, &mut before_step);
            st.step_times.pop();
            break;
        }
        if let Some(r) = case.remesh
            && k % r.every == 0
        {
            let rep = match r.lattice {
                LatticeKind::Cartesian(l) => l.remesh(p, r.threshold, |x| (x - origin).dot(&axis) >= r.start),
                LatticeKind::Sector(l) => l.remesh(p, r.threshold),
            };
            st.remeshes.push(
                json!({"step": k, "redistributed": rep.redistributed, "created": rep.created,
                                    "dropped_fraction": rep.dropped_fraction}),
            );
            if rep.dropped_fraction > DROPPED_WARNING && !dropped_warned {
                dropped_warned = true;
                let w = format!(
                    "step {k}: the redistribution dropped {:.2} % of Σ|α| below remesh_threshold = {} (lower \
                     it; not repeated for later redistributions)",
                    100.0 * rep.dropped_fraction,
                    r.threshold
                );
                say(&mut progress, &format!("warning: {w}"));
                st.warnings.push(w);
            }
            changed = true;
        }
        if changed {
            d = Diagnostics::of(p, stepper.t);
        }
        st.csv.push_str(&format!("{k},{}\n", d.csv_row()));
        let mut warnings = report.warnings;
        if let Some(est) = rhs.last_stats().and_then(|s| s.estimate)
            && !est.met
            && !fmm_warned
        {
            fmm_warned = true;
            warnings.push(format!(
                "step {k}: the FMM's sampled error (u {:.2e}, ∇u {:.2e}, 0 when not computed) is above fmm_tolerance = {:e}; \
                 results are less accurate than asked (not repeated for later steps)",
                est.err_u,
                est.err_gradu.unwrap_or(0.0),
                case.fmm_tolerance
            ));
        }
        for w in warnings {
            say(&mut progress, &format!("warning: {w}"));
            st.warnings.push(w);
        }
        st.step = k;
        st.t = stepper.t;
        progress(Progress::Step {
            done: k,
            total: case.steps,
        });
        if case.output_every > 0 && k % case.output_every == 0 {
            // The checkpoint first: a frame that cannot be written (a full disk) then stops a run
            // that can resume from this step.
            save(&mut st, &rhs)?;
            write(dir.join("diagnostics.csv"), st.csv.as_bytes())?;
            if let Err(e) = frame(k, &st.p, stepper.t) {
                say(
                    &mut progress,
                    &format!(
                        "frame {k} could not be written; the state after step {k} is in {}",
                        checkpoint::path_in(&dir).display()
                    ),
                );
                return Err(e);
            }
            say(
                &mut progress,
                &format!(
                    "step {k}/{}: t = {:.4} s, {} particles, max|α| = {:.3e}, {:.2} s/step",
                    case.steps,
                    stepper.t,
                    d.n,
                    d.max_alpha,
                    st.step_times.last().copied().unwrap_or(0.0)
                ),
            );
        }
    }
    write(dir.join("diagnostics.csv"), st.csv.as_bytes())?;
    save(&mut st, &rhs)?;
    let median = vortex_fmm::testing::median(&st.step_times);
    let d = Diagnostics::of(&st.p, stepper.t);
    let t = rhs.timing;
    let fmm_setting = case
        .fmm_fixed
        .map(|f| json!({"order": f.order, "theta": f.theta, "leaf_size": f.leaf_size}));
    let json = json!({
        "case": case.name, "method": "vpm", "J": null, "KT": null, "KQ10": null, "eta": null,
        "steps": st.step_times.len(), "t_total_s": elapsed_before + start.elapsed().as_secs_f64(), "t_step_median_s": median,
        "n_particles": d.n, "n_panels": 0, "t_end_s": stepper.t, "dt_s": case.dt,
        "dt_segments": st.dt_segments.iter().map(|&(from, dt)| json!({"from_step": from, "dt_s": dt})).collect::<Vec<_>>(),
        "z_images": case.z,
        "sigma_m": case.sigma, "h_m": case.h,
        "fmm_tolerance": if fmm_setting.is_some() { None } else { Some(case.fmm_tolerance) }, "fmm_setting": fmm_setting,
        "time_split_s": {"fmm": t.fmm_s, "pair_sums": t.pairs_s, "rhs_other": t.other_s},
        "diagnostics_start": {"total_alpha": d0.total_alpha.as_slice(), "linear_impulse": d0.linear_impulse.as_slice(),
                              "max_alpha": d0.max_alpha},
        "diagnostics_end": {"total_alpha": d.total_alpha.as_slice(), "linear_impulse": d.linear_impulse.as_slice(),
                            "angular_impulse": d.angular_impulse.as_slice(), "enstrophy": d.enstrophy, "max_alpha": d.max_alpha},
        "warnings": st.warnings, "stopped": failure.as_ref().map(|e| e.to_string()), "remeshes": st.remeshes,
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
