//! The command line end to end: `propwake check` and `propwake run` on a small case file, the
//! outputs of DESIGN §6 (summary.json fields, one CSV row per step, VTK frames), and a bad case
//! file reported with its key and a failing exit status.

use std::path::PathBuf;
use std::process::Command;

fn propwake() -> Command {
    Command::new(env!("CARGO_BIN_EXE_propwake"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("propwake-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const CASE: &str = r#"
method = "vpm"
[vpm]
steps = 4
dt_s = 0.04
viscosity_m2_s = 1e-4
fmm_tolerance = 1e-4
h_m = 0.1
output_every = 2
remesh_every = 2
[[vpm.rings]]
radius_m = 1.0
circulation_m2_s = 1.0
core_m = 0.15
"#;

#[test]
fn run_writes_summary_diagnostics_and_frames() {
    let dir = scratch("run");
    let case = dir.join("tiny_ring.toml");
    std::fs::write(&case, CASE).unwrap();
    let check = propwake().arg("check").arg(&case).output().unwrap();
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stderr));
    assert!(String::from_utf8_lossy(&check.stdout).contains("tiny_ring: vpm, 1 ring(s)"));

    let out = dir.join("out");
    let run = propwake()
        .arg("run")
        .arg(&case)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let folder = out.join("tiny_ring");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("summary.json")).unwrap()).unwrap();
    for key in [
        "case",
        "J",
        "KT",
        "KQ10",
        "eta",
        "steps",
        "t_total_s",
        "t_step_median_s",
        "n_particles",
        "n_panels",
        "method",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["method"], "vpm");
    assert_eq!(summary["steps"], 4);
    assert!(summary["stopped"].is_null());
    let remeshes = summary["remeshes"].as_array().unwrap();
    assert_eq!(remeshes.len(), 2, "steps 2 and 4");
    assert!(remeshes.iter().all(|r| r["created"].as_u64().unwrap() > 0));
    let csv = std::fs::read_to_string(folder.join("diagnostics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 5, "header + steps 0..=4");
    // Each frame holds the particles the CSV row of its step counts (redistribution changes them).
    let counts: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').nth(2).unwrap()).collect();
    assert_eq!(counts[4], summary["n_particles"].to_string());
    for k in [0, 2, 4] {
        let vtk = std::fs::read_to_string(folder.join(format!("particles_{k:05}.vtk"))).unwrap();
        assert!(vtk.contains(&format!("POINTS {} double", counts[k])), "frame {k}");
    }
    assert!(!folder.join("particles_00001.vtk").exists());
    assert!(
        std::fs::read_dir(&folder)
            .unwrap()
            .all(|e| !e.unwrap().path().to_string_lossy().ends_with(".tmp"))
    );
}

#[test]
fn bad_case_files_fail_with_the_key_named() {
    let dir = scratch("bad");
    for (name, text, needle) in [
        ("unit", CASE.replace("dt_s", "dt"), "unknown field `dt`"),
        ("negative", CASE.replace("h_m = 0.1", "h_m = -0.1"), "vpm.h_m = -0.1"),
        ("syntax", CASE.replace("[[vpm.rings]]", "[[vpm.rings"), "case file"),
    ] {
        let case = dir.join(format!("{name}.toml"));
        std::fs::write(&case, text).unwrap();
        for verb in ["check", "run"] {
            let o = propwake().arg(verb).arg(&case).output().unwrap();
            assert!(!o.status.success(), "{verb} {name} must fail");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains(needle), "{verb} {name}: {err}");
        }
    }
    let o = propwake().arg("run").arg(dir.join("missing.toml")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("cannot read case file"));
}
