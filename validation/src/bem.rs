//! Validation cases of the panel method (DESIGN §6–7):
//!
//! * `pptc-bem`: the PPTC VP1304 in open water by the panel method alone (one blade + 4 images,
//!   prescribed helical wake halfway between the inflow's and the geometric pitch, Schlichting
//!   friction, no hub), K_T and 10K_Q at J = 0.6–1.4
//!   against the blades-only experiment (smp'11 Table 4, n = 15 1/s); goal |ΔK_T| ≤ 3 % and
//!   |Δ10K_Q| ≤ 4 % at J = 0.8–1.2.

use std::path::Path;

use propwake::bem::openwater::{OpenWater, open_water};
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

/// `pptc-bem` (`--quick`: J = 1.0 only on a 30 × 12 mesh).
pub fn pptc(quick: bool) -> Result<Value, String> {
    let table_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/pptc_vp1304_geometry.csv");
    let table = BladeTable::load(&table_path, 0.125).map_err(|e| e.to_string())?;
    let blade = Blade {
        table: &table,
        section: &Naca66a08,
        rake_sign: RakeSign::PffDownstream,
        tip: 0.99,
    };
    let (n_half, n_radial) = if quick { (15, 12) } else { (30, 25) };
    let mut rows = Vec::new();
    let mut worst: f64 = 0.0;
    for (j, kt_exp, kq10_exp) in experiment()? {
        if quick && (j - 1.0).abs() > 1e-9 {
            continue;
        }
        let ow = OpenWater {
            j,
            ..OpenWater::default()
        };
        let r = open_water(&blade, n_half, n_radial, &ow).map_err(|e| e.to_string())?;
        let (dkt, dkq) = (r.kt / kt_exp - 1.0, 10.0 * r.kq / kq10_exp - 1.0);
        if (0.79..=1.21).contains(&j) {
            worst = worst.max((dkt.abs() / 0.03).max(dkq.abs() / 0.04));
        }
        eprintln!(
            "J = {j}: KT {:.4} ({:+.1} %), 10KQ {:.4} ({:+.1} %), {:.1} s",
            r.kt,
            100.0 * dkt,
            10.0 * r.kq,
            100.0 * dkq,
            r.t_s
        );
        rows.push(json!({
            "J": j, "KT": r.kt, "KQ10": 10.0 * r.kq, "eta": r.eta, "KT_exp": kt_exp, "KQ10_exp": kq10_exp,
            "dKT_rel": dkt, "dKQ10_rel": dkq, "KT_pressure": r.kt_pressure, "KQ10_pressure": 10.0 * r.kq_pressure,
            "kt_history": r.kt_history, "wake_pitch_over_D": r.wake_pitch.iter().map(|p| p / 0.25).collect::<Vec<_>>(),
            "n_panels": r.n_panels, "n_wake_panels": r.n_wake_panels, "t_point_s": r.t_s,
        }));
    }
    // Sensitivities at J = 1.0 (full run only): the rake sign, the mesh, the initial wake pitch.
    let mut sensitivity = Vec::new();
    if !quick {
        let kt_exp = experiment()?
            .iter()
            .find(|r| (r.0 - 1.0).abs() < 1e-9)
            .map_or(f64::NAN, |r| r.1);
        let variants: [(&str, RakeSign, usize, usize, f64); 6] = [
            ("rake read upstream", RakeSign::PffUpstream, 30, 25, 0.5),
            ("coarse mesh 40 × 16", RakeSign::PffDownstream, 20, 16, 0.5),
            ("fine mesh 80 × 35", RakeSign::PffDownstream, 40, 35, 0.5),
            ("wake pitch V_A/n", RakeSign::PffDownstream, 30, 25, 0.0),
            ("wake pitch geometric", RakeSign::PffDownstream, 30, 25, 1.0),
            (
                "2 alignment iterations (experimental)",
                RakeSign::PffDownstream,
                30,
                25,
                0.5,
            ),
        ];
        for (name, rake_sign, nh, nr, blend) in variants {
            let b = Blade { rake_sign, ..blade };
            let ow = OpenWater {
                j: 1.0,
                wake_pitch_blend: blend,
                align_iterations: if name.contains("alignment") { 2 } else { 0 },
                ..OpenWater::default()
            };
            let r = open_water(&b, nh, nr, &ow).map_err(|e| e.to_string())?;
            eprintln!("J = 1.0, {name}: KT {:.4}, 10KQ {:.4}", r.kt, 10.0 * r.kq);
            sensitivity.push(json!({"variant": name, "KT": r.kt, "KQ10": 10.0 * r.kq, "dKT_rel": r.kt / kt_exp - 1.0, "n_panels": r.n_panels, "t_s": r.t_s}));
        }
    }
    Ok(json!({
        "sensitivity_J1": sensitivity,
        "case": "pptc-bem",
        "reference": "SVA open-water test, blades only (smp'11 Table 4, n = 15 1/s); goal |ΔKT| ≤ 3 %, |Δ10KQ| ≤ 4 % at J = 0.8–1.2",
        "value": rows.iter().find(|r| (r["J"].as_f64().unwrap_or(0.0) - 1.0).abs() < 1e-9).map(|r| r["KT"].clone()),
        "rel_err": worst, "goal": 1.0, "pass": worst <= 1.0, "quick": quick,
        "mesh": format!("{} chordwise × {} radial per blade (+ caps)", 2 * n_half, n_radial),
        "points": rows,
    }))
}
