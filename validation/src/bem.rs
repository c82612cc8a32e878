//! Validation cases of the panel method (DESIGN §6–7):
//!
//! * `pptc-bem`: the PPTC VP1304 in open water by the panel method alone (one blade + 4 images,
//!   aligned helical wake, Schlichting friction; the workshop's ρ = 998.67 kg/m³ and ν = 1.070e-6
//!   m²/s), K_T and 10K_Q at J = 0.6–1.4 against the
//!   blades-only experiment (smp'11 Table 4, n = 15 1/s), goal |ΔK_T| ≤ 3 % and |Δ10K_Q| ≤ 4 %
//!   at J = 0.8–1.2, for the table of the issue: hub off and on × both readings of the rake
//!   column, the transitional friction line as a sensitivity, and at J = 1.0 a mesh study (40 × 16, 60 × 25, 80 × 35) and the wake's settings
//!   (no alignment; the first wake step; the pressure Kutta condition). The goal is judged on the case files' configuration
//!   (`validation/cases/pptc_bem_j1.0.toml`: no hub, rake downstream).
//! * `sphere`: a sphere in a uniform stream against Cp = 1 − (9/4) sin²θ, on three meshes.
//! * `wing`: the elliptic wing of aspect ratio 6 at 5° against lifting-line theory, on three
//!   meshes, with the lift's linearity in small angles.

use std::path::Path;

use propwake::bem::openwater::{Friction, OpenWater, open_water_with_hub};
use propwake::bem::reference;
use propwake::bem::solve::Kutta;
use propwake::geometry::hub::Hub;
use propwake::geometry::propeller::{Blade, BladeTable, RakeSign};
use propwake::geometry::section::Naca66a08;
use serde_json::{Value, json};

/// The blades-only experiment (J, K_T, 10K_Q) of `validation/data/pptc_open_water_experiment.csv`.
fn experiment() -> Result<Vec<(f64, f64, f64)>, String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/pptc_open_water_experiment.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(text
        .lines()
        .filter(|l| l.starts_with("smp11_table4_n15,"))
        .filter_map(|l| {
            let c: Vec<f64> = l.split(',').skip(2).take(3).filter_map(|v| v.parse().ok()).collect();
            (c.len() == 3).then(|| (c[0], c[1], c[2]))
        })
        .collect())
}

/// One configuration of the table.
struct Config {
    name: &'static str,
    hub: bool,
    rake: RakeSign,
    mesh: (usize, usize),
    ow: OpenWater,
}

/// `pptc-bem` (`--quick`: J = 1.0 only on a 30 × 12 mesh, with and without the hub).
pub fn pptc(quick: bool) -> Result<Value, String> {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("data");
    let table = BladeTable::load(&data.join("pptc_vp1304_geometry.csv"), 0.125).map_err(|e| e.to_string())?;
    let hub = Hub {
        nose: Hub::nose_from_table(&data.join("pptc_vp1304_hubcap_openwater.csv"), -0.025)
            .map_err(|e| e.to_string())?,
        circumferential: 8,
        cylinder_panels: 3,
        aft_revolutions: 1.0,
    };
    let exp = experiment()?;
    // The workshop's operating conditions (smp'11 case 2.1 set-up sheet: 17.5 °C fresh water).
    let base = OpenWater {
        rho: 998.67,
        nu: 1.070e-6,
        ..OpenWater::default()
    };
    let paper_mesh = if quick { (15, 12) } else { (30, 25) };
    let mut configs = vec![
        Config {
            name: "no hub, rake downstream (the case file)",
            hub: false,
            rake: RakeSign::PffDownstream,
            mesh: paper_mesh,
            ow: base,
        },
        Config {
            name: "hub, rake downstream",
            hub: true,
            rake: RakeSign::PffDownstream,
            mesh: paper_mesh,
            ow: base,
        },
    ];
    if !quick {
        configs.push(Config {
            name: "no hub, rake upstream",
            hub: false,
            rake: RakeSign::PffUpstream,
            mesh: paper_mesh,
            ow: base,
        });
        configs.push(Config {
            name: "hub, rake upstream",
            hub: true,
            rake: RakeSign::PffUpstream,
            mesh: paper_mesh,
            ow: base,
        });
        configs.push(Config {
            name: "no hub, rake downstream, transitional friction (Re_tr = 5e5)",
            hub: false,
            rake: RakeSign::PffDownstream,
            mesh: paper_mesh,
            ow: OpenWater {
                friction: Friction::Transitional { re_transition: 5e5 },
                ..base
            },
        });
    }
    let mut table_rows = Vec::new();
    // Each configuration's worst |ΔK_T|/3 % or |Δ10K_Q|/4 % at J = 0.8–1.2; `pass` is judged on
    // the first (the case files' configuration).
    let mut worst_by_config = vec![0.0f64; configs.len()];
    for (c, config) in configs.iter().enumerate() {
        let blade = Blade {
            table: &table,
            section: &Naca66a08,
            rake_sign: config.rake,
            tip: 0.99,
        };
        for &(j, kt_exp, kq10_exp) in &exp {
            if quick && (j - 1.0).abs() > 1e-9 {
                continue;
            }
            let ow = OpenWater { j, ..config.ow };
            let r = open_water_with_hub(&blade, config.mesh.0, config.mesh.1, &ow, config.hub.then_some(&hub))
                .map_err(|e| e.to_string())?;
            let (dkt, dkq) = (r.kt / kt_exp - 1.0, 10.0 * r.kq / kq10_exp - 1.0);
            if (0.79..=1.21).contains(&j) {
                worst_by_config[c] = worst_by_config[c].max((dkt.abs() / 0.03).max(dkq.abs() / 0.04));
            }
            eprintln!(
                "{}, J = {j}: KT {:.4} ({:+.1} %), 10KQ {:.4} ({:+.1} %), {:.1} s",
                config.name,
                r.kt,
                100.0 * dkt,
                10.0 * r.kq,
                100.0 * dkq,
                r.t_s
            );
            table_rows.push(json!({
                "config": config.name, "J": j, "KT": r.kt, "KQ10": 10.0 * r.kq, "eta": r.eta,
                "KT_exp": kt_exp, "KQ10_exp": kq10_exp, "dKT_rel": dkt, "dKQ10_rel": dkq,
                "KT_pressure": r.kt_pressure, "KQ10_pressure": 10.0 * r.kq_pressure, "kt_history": r.kt_history,
                "wake_pitch_over_D": r.wake_pitch.iter().map(|p| p / 0.25).collect::<Vec<_>>(),
                "n_panels": r.n_panels, "n_hub_panels": r.n_hub_panels, "n_wake_panels": r.n_wake_panels,
                "t_point_s": r.t_s,
            }));
        }
    }
    // At J = 1.0 (full run only): the mesh and the wake's settings, no hub, rake downstream.
    let mut study = Vec::new();
    if !quick {
        let (kt_exp, kq10_exp) = exp
            .iter()
            .find(|r| (r.0 - 1.0).abs() < 1e-9)
            .map_or((f64::NAN, f64::NAN), |r| (r.1, r.2));
        let variants: [(&str, (usize, usize), OpenWater); 6] = [
            ("coarse mesh 40 × 16", (20, 16), base),
            ("fine mesh 80 × 35", (40, 35), base),
            (
                "no alignment (pitch halfway between V_A/n and P)",
                (30, 25),
                OpenWater {
                    align_iterations: 0,
                    ..base
                },
            ),
            (
                "first wake step = full step",
                (30, 25),
                OpenWater {
                    wake_first_step: 1.0,
                    ..base
                },
            ),
            (
                "pressure Kutta condition",
                (30, 25),
                OpenWater {
                    kutta: Kutta::Pressure { iterations: 10 },
                    ..base
                },
            ),
            (
                "wake 60 panels per turn",
                (30, 25),
                OpenWater {
                    steps_per_revolution: 60,
                    ..base
                },
            ),
        ];
        let blade = Blade {
            table: &table,
            section: &Naca66a08,
            rake_sign: RakeSign::PffDownstream,
            tip: 0.99,
        };
        for (name, (nh, nr), ow) in variants {
            let r =
                open_water_with_hub(&blade, nh, nr, &OpenWater { j: 1.0, ..ow }, None).map_err(|e| e.to_string())?;
            eprintln!(
                "J = 1.0, {name}: KT {:.4}, 10KQ {:.4}, {:.1} s",
                r.kt,
                10.0 * r.kq,
                r.t_s
            );
            study.push(json!({"variant": name, "KT": r.kt, "KQ10": 10.0 * r.kq, "dKT_rel": r.kt / kt_exp - 1.0,
                "dKQ10_rel": 10.0 * r.kq / kq10_exp - 1.0, "n_panels": r.n_panels, "kt_history": r.kt_history, "t_s": r.t_s}));
        }
    }
    let worst = worst_by_config[0];
    let value = table_rows
        .iter()
        .find(|r| r["config"] == configs[0].name && (r["J"].as_f64().unwrap_or(0.0) - 1.0).abs() < 1e-9)
        .map(|r| r["KT"].clone());
    Ok(json!({
        "case": "pptc-bem",
        "reference": "SVA open-water test, blades only (smp'11 Table 4, n = 15 1/s); goal |ΔKT| ≤ 3 %, |Δ10KQ| ≤ 4 % at J = 0.8–1.2 (no hub, rake downstream)",
        "value": value,
        "rel_err": worst, "goal": 1.0, "pass": worst <= 1.0, "quick": quick,
        "goal_by_config": configs.iter().zip(&worst_by_config).map(|(c, &w)| json!({
            "config": c.name, "rel_err": w, "pass": w <= 1.0})).collect::<Vec<_>>(),
        "mesh": format!("{} chordwise × {} radial per blade (+ caps)", 2 * paper_mesh.0, paper_mesh.1),
        "points": table_rows,
        "study_J1": study,
    }))
}

/// `sphere`: max |Cp − (1 − 9/4 sin²θ)| over the panels of a unit sphere in a uniform stream on
/// three meshes (320, 768 and 2000 panels; `--quick`: the first two). Goal (the issue's): ≤ 1 % at
/// about 2000 panels, and an error that falls with refinement.
pub fn sphere(quick: bool) -> Result<Value, String> {
    let meshes: &[(usize, usize)] = if quick {
        &[(16, 20), (24, 32)]
    } else {
        &[(16, 20), (24, 32), (40, 50)]
    };
    let mut rows = Vec::new();
    let mut errors = Vec::new();
    for &(n_polar, n_azimuth) in meshes {
        let start = std::time::Instant::now();
        let error = reference::sphere_cp_error(n_polar, n_azimuth).map_err(|e| e.to_string())?;
        eprintln!("sphere: {} panels, max |ΔCp| = {error:.3e}", n_polar * n_azimuth);
        errors.push(error);
        rows.push(
            json!({"n_polar": n_polar, "n_azimuth": n_azimuth, "panels": n_polar * n_azimuth,
                         "max_cp_error": error, "t_s": start.elapsed().as_secs_f64()}),
        );
    }
    let value = errors.last().copied().unwrap_or(f64::NAN);
    let converging = errors.windows(2).all(|w| w[1] < w[0]);
    let goal = 0.01;
    Ok(json!({
        "case": "sphere",
        "reference": "potential flow Cp = 1 - (9/4) sin^2(theta); goal max |dCp| <= 0.01 at about 2000 panels, falling with refinement",
        "value": value, "rel_err": value, "goal": goal, "pass": value <= goal && converging,
        "converging": converging, "meshes": rows,
    }))
}

/// `wing`: C_L of the elliptic wing (AR 6, NACA 0012) at 5° on three meshes (320, 768 and 1728
/// panels; `--quick`: the first two), from the pressure and from the wake's circulation, against
/// lifting-line theory with Helmbold's correction; on the 768-panel mesh also C_L at 2.5° and 0°
/// (linear in small angles, zero for the symmetric section). Goal: within 5 % of Helmbold (at AR 6
/// Prandtl's and Helmbold's forms of lifting-line theory themselves differ by 5 %; DESIGN §7
/// quotes Prandtl's thin-wing 0.411), C_L(2.5°)/C_L(5°) = 0.5 within 0.01, |C_L(0°)| ≤ 1e-10.
pub fn wing(quick: bool) -> Result<Value, String> {
    let meshes: &[(usize, usize)] = if quick {
        &[(10, 16), (16, 24)]
    } else {
        &[(10, 16), (16, 24), (24, 36)]
    };
    let helmbold = reference::helmbold_cl(6.0, 0.12, 5.0);
    let prandtl = std::f64::consts::TAU * 5f64.to_radians() / (1.0 + 2.0 / 6.0);
    let lift = |alpha: f64, n_half: usize, n_span: usize| {
        reference::elliptic_wing_lift(alpha, n_half, n_span, Kutta::Linear).map_err(|e| e.to_string())
    };
    let mut rows = Vec::new();
    let mut last = None;
    for &(n_half, n_span) in meshes {
        let start = std::time::Instant::now();
        let l = lift(5.0, n_half, n_span)?;
        eprintln!(
            "wing: {} panels, CL {:.4} (pressure), {:.4} (Kutta-Joukowski), Helmbold {helmbold:.4}",
            l.panels, l.cl_pressure, l.cl_kutta_joukowski
        );
        rows.push(
            json!({"n_half": n_half, "n_span": n_span, "panels": l.panels, "cl_pressure": l.cl_pressure,
                         "cl_kutta_joukowski": l.cl_kutta_joukowski, "trailing_edge_dcp": l.trailing_edge_jump,
                         "t_s": start.elapsed().as_secs_f64()}),
        );
        last = Some(l);
    }
    let l = last.ok_or("no mesh")?;
    let at_5 = lift(5.0, 16, 24)?.cl_pressure;
    let ratio = lift(2.5, 16, 24)?.cl_pressure / at_5;
    let at_0 = lift(0.0, 16, 24)?.cl_pressure;
    let rel_err = l.cl_pressure / helmbold - 1.0;
    let pass = rel_err.abs() <= 0.05 && (ratio - 0.5).abs() <= 0.01 && at_0.abs() <= 1e-10;
    Ok(json!({
        "case": "wing",
        "reference": "lifting-line theory with Helmbold's aspect-ratio correction, a0 = 2 pi (1 + 0.77 t/c): CL(5 deg) at AR 6; goal within 5 %",
        "value": l.cl_pressure, "rel_err": rel_err, "goal": 0.05, "pass": pass,
        "cl_helmbold": helmbold, "cl_prandtl_thin": prandtl,
        "cl_kutta_joukowski": l.cl_kutta_joukowski, "rel_err_kutta_joukowski": l.cl_kutta_joukowski / helmbold - 1.0,
        "cl_ratio_2p5_to_5deg": ratio, "cl_0deg": at_0, "meshes": rows,
    }))
}
