//! `propwake`: the propeller solver's command line (DESIGN §5.5). `run [CASE]` runs a case file
//! (`method = "vpm"`: free vortex particles; `method = "bem"`: a propeller in open water by the
//! panel method; without CASE the PPTC at J = 1.0, [`DEFAULT_CASE`]) into `out/<case>/`; `sweep CASE --j …` runs a panel-method case at several
//! advance ratios (the open-water curve and its plot); `check CASE` validates a case file without
//! running it; `ring` is the engine check: the on-axis velocity of a thin
//! Gaussian vortex ring from the FMM, against the direct sum and u(z) = Γ R² / (2 (R² + z²)^{3/2}).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use propwake::bem::study;
use propwake::case::{BemCase, Case, VpmCase};
use propwake::output::Progress;
use propwake::vpm::simulation;

use clap::{Parser, Subcommand};
use vortex_fmm::{Fmm, FmmParams, Gaussian, Output, Par, Sources, Targets, Vec3, direct};

/// The case `propwake run` runs without a case file, in the source tree the binary was built from
/// (its data files are found relative to it, like any case's).
const DEFAULT_CASE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/validation/cases/pptc_bem_j1.0.toml");

#[derive(Parser)]
#[command(
    name = "propwake",
    about = "Boundary-element / vortex-particle propeller solver (panel-method and vortex-particle cases)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs a case file (TOML) and writes out/<case>/summary.json and the method's fields
    /// (vpm: diagnostics.csv and VTK frames; bem: blade.vtk and circulation.csv).
    Run {
        /// The case file, e.g. validation/cases/pptc_bem_j1.0.toml or ring_gaussian.toml. Without
        /// one, the built-in default: the PPTC VP1304 at J = 1.0 by the panel method alone
        /// (validation/cases/pptc_bem_j1.0.toml of this source tree; about 5 s).
        case: Option<PathBuf>,
        /// Folder the case's output folder goes into.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Continue a particle-method run from out/<case>/checkpoint.bin (written at every VTK
        /// frame, at the end, and before a step that failed) up to the case's `steps`; only
        /// `steps`, `output_every` and `dt_s` may have changed since.
        #[arg(long)]
        resume: bool,
    },
    /// Runs a panel-method case at several advance ratios: out/<case>/open_water.csv and .png
    /// (against the case's experiment) and summary.json.
    Sweep {
        /// The case file (method = "bem").
        case: PathBuf,
        /// Advance ratios, comma-separated, each in (0, 5]. (Values that look like flags, "-1",
        /// are taken as values, so that the range check reports them.)
        #[arg(
            long,
            value_delimiter = ',',
            allow_hyphen_values = true,
            default_value = "0.6,0.8,1.0,1.2,1.4"
        )]
        j: Vec<f64>,
        /// Folder the case's output folder goes into.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
    /// Checks a case file and prints what it would run.
    Check {
        /// The case file.
        case: PathBuf,
    },
    /// On-axis velocity of a vortex ring (Γ = 1, R = 1) of Gaussian particles: FMM, direct, analytic.
    Ring {
        /// Particles along the ring (3 to 10⁸: fewer is no ring, more would not fit in memory).
        #[arg(long, default_value_t = 20_000,
              value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(3..=100_000_000))]
        particles: usize,
        /// Core size σ / R (the analytic u(z) is that of a thin ring: σ/R ≪ 1). A negative value
        /// is taken as a value, so that the core-size check reports it.
        #[arg(long, default_value_t = 0.02, allow_hyphen_values = true)]
        sigma: f64,
        /// Expansion order.
        #[arg(long, default_value_t = 8)]
        order: usize,
        /// Opening angle.
        #[arg(long, default_value_t = 0.5)]
        theta: f64,
    },
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Run { case, out, resume } => {
            let case = case.unwrap_or_else(|| {
                let default = PathBuf::from(DEFAULT_CASE);
                eprintln!(
                    "no case file given: running the built-in default, {} (the PPTC VP1304 at J = 1.0 by the \
                     panel method alone; DESIGN's hybrid default is not built yet)",
                    default.display()
                );
                default
            });
            let mut bar = StepBar::default();
            let result = Case::load(&case).map_err(|e| e.to_string()).and_then(|c| match c {
                Case::Vpm(c) if resume => simulation::resume(&c, &out, |p| bar.report(p)).map_err(|e| e.to_string()),
                Case::Vpm(c) => simulation::run(&c, &out, |p| bar.report(p)).map_err(|e| e.to_string()),
                Case::Bem(_) if resume => Err(
                    "--resume continues particle-method runs (method = \"vpm\"); a panel-method run is \
                         a steady solution: run it without --resume"
                        .to_string(),
                ),
                Case::Bem(c) => study::run(&c, &out).map_err(|e| e.to_string()),
            });
            bar.finish();
            report(result)
        }
        Command::Sweep { case, j, out } => report(
            BemCase::load(&case)
                .map_err(|e| e.to_string())
                .and_then(|c| study::sweep(&c, &j, &out, |line| eprintln!("{line}")).map_err(|e| e.to_string())),
        ),
        Command::Check { case } => match Case::load(&case) {
            Ok(Case::Vpm(c)) => {
                check_vpm(&c);
                ExitCode::SUCCESS
            }
            Ok(Case::Bem(c)) => {
                let ow = &c.open_water;
                println!(
                    "{}: bem, {} ({} stations, D = {} m, the table's lengths × {}), {} blades, {} × {} panels per blade, tip {} R, \
                     J = {}, n = {} 1/s, ρ = {} kg/m³, ν = {:e} m²/s, friction {:?}, wake {} turns × {} \
                     (first step {}), pitch blend {}, {} alignment iterations, hub: {}, experiment: {}",
                    c.name,
                    c.geometry.display(),
                    c.table.r_r.len(),
                    2.0 * c.table.radius,
                    c.table.scale,
                    ow.blades,
                    2 * c.n_half,
                    c.n_radial,
                    c.tip,
                    ow.j,
                    ow.n_rps,
                    ow.rho,
                    ow.nu,
                    ow.friction,
                    ow.revolutions,
                    ow.steps_per_revolution,
                    ow.wake_first_step,
                    ow.wake_pitch_blend,
                    ow.align_iterations,
                    c.hub.as_ref().map_or("none".to_string(), |h| format!(
                        "{} nose-cap points, {} panels across the sector, {} turns behind the blades",
                        h.nose.len(),
                        h.circumferential,
                        h.aft_revolutions
                    )),
                    c.experiment
                        .as_ref()
                        .map_or("none".to_string(), |e| format!("{} points", e.len()))
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Ring {
            particles,
            sigma,
            order,
            theta,
        } => match ring(particles, sigma, order, theta) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

/// Prints a run's summary JSON (stdout) and its folder (stderr), or its error.
/// A particle-method run's progress on stderr: on a terminal a bar of the steps done, with the
/// elapsed time and an estimate of the time left, and the run's lines printed above it; elsewhere
/// (a log file, a pipe) the lines alone.
#[derive(Default)]
struct StepBar {
    bar: Option<indicatif::ProgressBar>,
}

impl StepBar {
    fn report(&mut self, p: Progress<'_>) {
        match p {
            Progress::Line(line) => match &self.bar {
                Some(bar) => bar.println(line),
                None => eprintln!("{line}"),
            },
            Progress::Step { done, total } => {
                if self.bar.is_none() && std::io::stderr().is_terminal() {
                    let bar = indicatif::ProgressBar::new(total as u64);
                    let style = indicatif::ProgressStyle::with_template(
                        "{wide_bar} step {pos}/{len}, {elapsed_precise} elapsed, about {eta_precise} left",
                    );
                    if let Ok(style) = style {
                        bar.set_style(style);
                    }
                    // A resumed run starts part-way: its rate is measured from here.
                    bar.set_position(done as u64);
                    bar.reset_eta();
                    self.bar = Some(bar);
                }
                if let Some(bar) = &self.bar {
                    bar.set_position(done as u64);
                }
            }
        }
    }

    /// Removes the bar before the run's result is printed.
    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn report(result: Result<propwake::output::RunSummary, String>) -> ExitCode {
    match result {
        Ok(summary) => {
            // A closed pipe (`| head`) is not an error of the run, whose files are written.
            let _ = writeln!(std::io::stdout(), "{}", summary.json);
            eprintln!("outputs in {}", summary.dir.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn check_vpm(c: &VpmCase) {
    let n: usize = c
        .rings
        .iter()
        .map(|r| {
            let mut p = propwake::vpm::Particles::new(c.sigma).expect("validated σ");
            r.add_to(&mut p).map(|_| p.len()).unwrap_or(0)
        })
        .sum();
    println!(
        "{}: vpm, {} ring(s), {n} particles (σ = {:.4e} m, h = {:.4e} m), {} steps of {:e} s, {:?}, \
         stretching {:?}, ν = {:e} m²/s, FMM {}, Z = {}",
        c.name,
        c.rings.len(),
        c.sigma,
        c.h,
        c.steps,
        c.dt,
        c.scheme,
        c.physics.stretching,
        c.physics.viscosity,
        c.fmm_fixed.map_or_else(
            || format!("tolerance {:e}", c.fmm_tolerance),
            |f| format!("p = {}, θ = {}, leaf {}", f.order, f.theta, f.leaf_size)
        ),
        c.z
    );
}

fn ring(n: usize, sigma: f64, order: usize, theta: f64) -> Result<(), vortex_fmm::FmmError> {
    let (gamma, radius) = (1.0, 1.0);
    let ds = std::f64::consts::TAU * radius / n.max(1) as f64;
    let angles = (0..n).map(|i| std::f64::consts::TAU * i as f64 / n as f64);
    let positions: Vec<Vec3> = angles
        .clone()
        .map(|t| Vec3::new(radius * t.cos(), radius * t.sin(), 0.0))
        .collect();
    let alpha: Vec<Vec3> = angles
        .map(|t| Vec3::new(-t.sin(), t.cos(), 0.0) * (gamma * ds))
        .collect();
    let probes: Vec<Vec3> = (0..=4000).map(|k| Vec3::new(0.0, 0.0, 0.0005 * k as f64)).collect();
    let sources = Sources::new(&positions).with_vortex(&alpha);
    let kernel = Gaussian::new(sigma * radius)?;
    let mut fmm = Fmm::new(kernel, FmmParams::with_order_theta(order, theta))?;
    let (field, stats) = fmm.evaluate(&sources, Targets::Points(&probes), Output::Velocity)?;
    let exact = direct::evaluate(
        &kernel,
        &sources,
        Targets::Points(&probes),
        Output::Velocity,
        Par::Rayon,
    )?;
    println!(
        "{:>6} {:>14} {:>14} {:>14} {:>10}",
        "z/R", "u_z FMM", "u_z direct", "u_z analytic", "rel err"
    );
    let mut worst = 0.0f64;
    for (k, ((p, u), d)) in probes.iter().zip(&field.velocity).zip(&exact.velocity).enumerate() {
        let analytic = gamma * radius * radius / (2.0 * (radius * radius + p.z * p.z).powf(1.5));
        let err = (u.z - analytic).abs() / analytic;
        worst = worst.max(err);
        if k % 500 == 0 {
            println!(
                "{:>6.2} {:>14.10} {:>14.10} {:>14.10} {:>10.2e}",
                p.z, u.z, d.z, analytic, err
            );
        }
    }
    println!(
        "largest relative error over {} probes on 0 ≤ z ≤ 2R: {worst:.2e}",
        probes.len()
    );
    println!(
        "FMM: {:.4} s, {} M2L, {} near pairs",
        stats.t_total_s, stats.n_m2l, stats.n_p2p_pairs
    );
    Ok(())
}
