//! The command line end to end: `propwake check` and `propwake run` on a small case file, the
//! outputs of DESIGN §6 (summary.json fields, one CSV row per step, VTK frames), and a bad case
//! file reported with its key and a failing exit status.

use std::path::{Path, PathBuf};
use std::process::Command;

fn propwake() -> Command {
    Command::new(env!("CARGO_BIN_EXE_propwake"))
}

/// `propwake run CASE --out OUT`, with `--resume` if asked.
fn run_case(case: &Path, out: &Path, resume: bool) -> std::process::Output {
    let mut c = propwake();
    c.arg("run").arg(case).arg("--out").arg(out);
    if resume {
        c.arg("--resume");
    }
    c.output().unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("propwake-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes the case `name` with `text` into `dir`, checks it (its description contains `described`)
/// and runs it into `dir/out`: its output folder and summary.json.
fn check_and_run(dir: &Path, name: &str, text: &str, described: &str) -> (PathBuf, serde_json::Value) {
    let case = dir.join(format!("{name}.toml"));
    std::fs::write(&case, text).unwrap();
    let check = propwake().arg("check").arg(&case).output().unwrap();
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stderr));
    assert!(String::from_utf8_lossy(&check.stdout).contains(described));
    let out = dir.join("out");
    let run = propwake()
        .arg("run")
        .arg(&case)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let folder = out.join(name);
    let summary = serde_json::from_str(&std::fs::read_to_string(folder.join("summary.json")).unwrap()).unwrap();
    (folder, summary)
}

/// The fields DESIGN §6 asks of every summary.json, and `extra` ones.
fn assert_summary_fields(summary: &serde_json::Value, extra: &[&str]) {
    let contract = [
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
    ];
    for key in contract.iter().chain(extra) {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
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
    let (folder, summary) = check_and_run(&dir, "tiny_ring", CASE, "tiny_ring: vpm, 1 ring(s)");
    assert_summary_fields(&summary, &[]);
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

/// `propwake run` of a fixed-setting case to step 4 in one go, and to step 2 then `--resume`d
/// to step 4: the particles and every diagnostics row are the same bits (a fixed FMM setting, a
/// deterministic PSE and redistribution, integrators that keep nothing between steps), and the
/// summary covers the whole run. Resuming refuses a changed case, a run already at its last step,
/// a missing or corrupt checkpoint, and a panel-method case, each with its reason.
#[test]
fn a_resumed_run_is_the_uninterrupted_run_bit_for_bit() {
    let dir = scratch("resume");
    let fixed = CASE.replace(
        "fmm_tolerance = 1e-4",
        "fmm_order = 8\nfmm_theta = 0.5\nfmm_leaf_size = 32",
    );
    let write_case = |name: &str, steps: usize, text: &str| {
        let case = dir.join(format!("{name}.toml"));
        std::fs::write(&case, text.replace("steps = 4", &format!("steps = {steps}"))).unwrap();
        case
    };
    let run = |case: &Path, out: &str, resume: bool| run_case(case, &dir.join(out), resume);
    let whole = write_case("ring", 4, &fixed);
    assert!(run(&whole, "whole", false).status.success());
    let half = write_case("ring", 2, &fixed);
    let o = run(&half, "parts", false);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let whole = write_case("ring", 4, &fixed);
    let o = run(&whole, "parts", true);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let Ok(propwake::case::Case::Vpm(case)) = propwake::case::Case::load(&whole) else {
        panic!("a particle-method case");
    };
    let state = |out: &str| {
        let path = dir.join(out).join("ring").join("checkpoint.bin");
        propwake::output::checkpoint::Checkpoint::read_for(&path, &case).unwrap()
    };
    let (a, b) = (state("whole"), state("parts"));
    let bits = |v: &[[f64; 3]]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!((a.step, b.step), (4, 4));
    assert!(
        bits(&a.x) == bits(&b.x) && bits(&a.alpha) == bits(&b.alpha),
        "particles differ"
    );
    assert!(a.volume.iter().zip(&b.volume).all(|(u, v)| u.to_bits() == v.to_bits()));
    assert_eq!(a.t.to_bits(), b.t.to_bits());
    assert_eq!(a.csv, b.csv, "diagnostics rows");
    assert_eq!(a.remeshes, b.remeshes);
    assert_eq!(
        std::fs::read_to_string(dir.join("parts/ring/diagnostics.csv")).unwrap(),
        a.csv
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("parts/ring/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 4);
    assert_eq!(summary["remeshes"].as_array().unwrap().len(), 2);
    assert_eq!(summary["fmm_setting"]["order"], 8);
    assert!(summary["fmm_tolerance"].is_null());

    let fails_with = |case: &Path, out: &str, needle: &str| {
        let o = run(case, out, true);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{needle}: {err}");
    };
    fails_with(&whole, "parts", "nothing to resume: the checkpoint is at step 4");
    let other = write_case(
        "ring",
        6,
        &fixed.replace("viscosity_m2_s = 1e-4", "viscosity_m2_s = 2e-4"),
    );
    fails_with(&other, "parts", "was written by another case or other settings");
    fails_with(&other, "nowhere", "checkpoint");
    std::fs::write(dir.join("parts/ring/checkpoint.bin"), b"not a checkpoint").unwrap();
    let longer = write_case("ring", 6, &fixed);
    fails_with(&longer, "parts", "cannot be read");
    let bem = dir.join("prop.toml");
    std::fs::write(&bem, bem_case()).unwrap();
    fails_with(&bem, "parts", "--resume continues particle-method runs");
}

/// A step 1000× too long blows the ring up (|α| or |u| beyond the guard's bound, or the step
/// check refuses it): the run fails with the reason in `stopped`, leaves the checkpoint of the
/// state before the failing step, and `--resume` with the case's own step then runs to the end.
#[test]
fn a_blown_up_run_resumes_with_a_smaller_step() {
    let dir = scratch("blowup");
    let case = dir.join("ring.toml");
    let out = dir.join("out");
    let run = |text: &str, resume: bool| {
        std::fs::write(&case, text).unwrap();
        run_case(&case, &out, resume)
    };
    let o = run(&CASE.replace("dt_s = 0.04", "dt_s = 40.0"), false);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the run must stop: {err}");
    assert!(err.contains("the state after step 0 is in"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ring/summary.json")).unwrap()).unwrap();
    assert!(summary["stopped"].is_string() && summary["steps"] == 0, "{summary}");
    let o = run(CASE, true);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ring/summary.json")).unwrap()).unwrap();
    assert!(summary["stopped"].is_null() && summary["steps"] == 4, "{summary}");
    // The failed step's Δt took no step: only the case's own is recorded.
    assert_eq!(
        summary["dt_segments"],
        serde_json::json!([{"from_step": 1, "dt_s": 0.04}])
    );
    // Extended by two steps of half the length: both steps are recorded, and the time adds up.
    let o = run(
        &CASE
            .replace("steps = 4", "steps = 6")
            .replace("dt_s = 0.04", "dt_s = 0.02"),
        true,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ring/summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["dt_segments"],
        serde_json::json!([{"from_step": 1, "dt_s": 0.04}, {"from_step": 5, "dt_s": 0.02}]),
        "{summary}"
    );
    let t_end = summary["t_end_s"].as_f64().unwrap_or(f64::NAN);
    // 4 × 0.04 + 2 × 0.02 = 0.2, summed step by step in f64: a few ulps.
    assert!((t_end - 0.2).abs() < 1e-14, "{t_end}");
}

/// `propwake run` without a case file runs the built-in default, the PPTC at J = 1.0 by the panel
/// method, and says so. K_T within 3 % of the experiment's 0.3994 is the issue's goal for this
/// point (validation/README.md: +1.6 %).
#[test]
fn run_without_a_case_runs_the_built_in_default() {
    let dir = scratch("default");
    let o = propwake()
        .arg("run")
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("built-in default"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/pptc_bem_j1.0/summary.json")).unwrap()).unwrap();
    let kt = summary["KT"].as_f64().unwrap_or(f64::NAN);
    assert!(
        summary["method"] == "bem" && (kt / 0.3994 - 1.0).abs() < 0.03,
        "{summary}"
    );
}

/// A frame that cannot be written (here a folder in its place) stops the run after the
/// checkpoint of its step is written, so `--resume` starts from that step, not from the last frame.
#[test]
fn a_frame_that_cannot_be_written_leaves_the_checkpoint_of_its_step() {
    let dir = scratch("frame");
    let case = dir.join("ring.toml");
    let out = dir.join("out");
    let run = |steps: usize, resume: bool| {
        std::fs::write(&case, CASE.replace("steps = 4", &format!("steps = {steps}"))).unwrap();
        run_case(&case, &out, resume)
    };
    assert!(run(2, false).status.success());
    let blocker = out.join("ring/particles_00004.vtk");
    std::fs::create_dir_all(blocker.join("x")).unwrap();
    let o = run(4, true);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("frame 4 could not be written; the state after step 4 is in")
            && err.contains("particles_00004.vtk"),
        "{err}"
    );
    std::fs::remove_dir_all(&blocker).unwrap();
    // The checkpoint is at step 4: nothing is left to resume.
    let o = run(4, true);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("the checkpoint is at step 4"),
        "{err}"
    );
}

/// A fresh run removes the frames, summary and checkpoint an earlier run of the case left (a
/// shorter run would leave valid-looking frames of the old one beside its own), and a damaged
/// checkpoint is refused by its checksum rather than resumed.
#[test]
fn a_fresh_run_clears_the_old_outputs_and_a_damaged_checkpoint_is_refused() {
    let dir = scratch("fresh");
    let (folder, _) = check_and_run(&dir, "ring", CASE, "ring: vpm");
    assert!(folder.join("particles_00004.vtk").exists());
    let checkpoint = folder.join("checkpoint.bin");
    let mut bytes = std::fs::read(&checkpoint).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x10;
    std::fs::write(&checkpoint, &bytes).unwrap();
    let case = dir.join("ring.toml");
    std::fs::write(&case, CASE.replace("steps = 4", "steps = 6")).unwrap();
    let o = propwake()
        .args(["run", "--resume", "--out"])
        .arg(dir.join("out"))
        .arg(&case)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("checksum does not match"), "{err}");
    let shorter = CASE
        .replace("steps = 4", "steps = 3")
        .replace("output_every = 2", "output_every = 3");
    check_and_run(&dir, "ring", &shorter, "ring: vpm");
    let frames: Vec<String> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("particles_"))
        .collect();
    let mut frames = frames;
    frames.sort();
    assert_eq!(frames, ["particles_00000.vtk", "particles_00003.vtk"]);
}

/// A run whose deletion plane removes every particle stops with the key named (not a hint at
/// the time step, which is for blow-ups), and does not go on with an empty scene.
#[test]
fn deleting_every_particle_stops_the_run_with_the_key_named() {
    let dir = scratch("deleted");
    let case = dir.join("ring.toml");
    std::fs::write(&case, CASE.replace("h_m = 0.1", "h_m = 0.1\ndelete_behind_m = -5.0")).unwrap();
    let o = propwake()
        .arg("run")
        .arg(&case)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("delete_behind_m"), "{err}");
    assert!(!err.contains("smaller dt_s"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/ring/summary.json")).unwrap()).unwrap();
    assert!(
        summary["stopped"]
            .as_str()
            .is_some_and(|s| s.contains("every particle was deleted")),
        "{summary}"
    );
    // Its checkpoint is the consistent state before that step: resuming reads it and stops again.
    let o = propwake()
        .args(["run", "--resume", "--out"])
        .arg(dir.join("out"))
        .arg(&case)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("every particle was deleted"),
        "{err}"
    );
}

/// A fixed FMM setting is checked like every other key.
#[test]
fn a_fixed_fmm_setting_is_validated() {
    let dir = scratch("fixed");
    for (name, text, needle) in [
        (
            "theta",
            CASE.replace("fmm_tolerance = 1e-4", "fmm_order = 8\nfmm_theta = 1.5"),
            "vpm.fmm_theta = 1.5",
        ),
        (
            "order",
            CASE.replace("fmm_tolerance = 1e-4", "fmm_order = 40"),
            "vpm.fmm_order = 40",
        ),
        (
            "alone",
            CASE.replace("fmm_tolerance = 1e-4", "fmm_leaf_size = 32"),
            "needs vpm.fmm_order",
        ),
        (
            "both",
            CASE.replace("fmm_tolerance = 1e-4", "fmm_tolerance = 1e-4\nfmm_order = 8"),
            "not both",
        ),
    ] {
        let case = dir.join(format!("{name}.toml"));
        std::fs::write(&case, text).unwrap();
        let o = propwake().arg("check").arg(&case).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{name}: {err}");
    }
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

/// A coarse panel-method case (12 × 6 panels per blade, a short wake, 1 alignment iteration) on
/// the PPTC table of the repository.
fn bem_case() -> String {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data");
    format!(
        r#"
method = "bem"
[bem]
geometry = "{}"
diameter_m = 0.25
chordwise_panels = 12
radial_panels = 6
j = 1.0
n_rps = 15.0
wake_revolutions = 1.0
wake_steps_per_revolution = 12
align_iterations = 1
experiment = "{}"
"#,
        data.join("pptc_vp1304_geometry.csv").display(),
        data.join("pptc_open_water_experiment.csv").display()
    )
}

#[test]
fn bem_run_and_sweep_write_their_outputs() {
    let dir = scratch("bem");
    let case = dir.join("tiny_prop.toml");
    let out = dir.join("out");
    let (folder, summary) = check_and_run(&dir, "tiny_prop", &bem_case(), "tiny_prop: bem");
    assert_summary_fields(&summary, &["KT_measured", "dKT_rel"]);
    assert_eq!(summary["method"], "bem");
    assert_eq!(
        summary["steps"], 2,
        "one solve, one alignment iteration and the final solve"
    );
    let f = |k: &str| summary[k].as_f64().unwrap();
    // η = J K_T/(2π K_Q) of the reported values; the measured point at J = 1.0 is the table's.
    assert!((f("eta") - f("J") * f("KT") / (std::f64::consts::TAU * f("KQ10") / 10.0)).abs() < 1e-12);
    assert!((f("KT_measured") - 0.3994).abs() < 1e-12);
    assert!(f("KT") > 0.0 && f("KQ10") > 0.0);
    let vtk = std::fs::read_to_string(folder.join("blade.vtk")).unwrap();
    assert!(vtk.contains("SCALARS Kp double 1") && vtk.contains("SCALARS mu double 1"));
    assert_eq!(
        std::fs::read_to_string(folder.join("circulation.csv"))
            .unwrap()
            .lines()
            .count(),
        1 + 6
    );

    let sweep = propwake()
        .args(["sweep"])
        .arg(&case)
        .args(["--j", "0.8,1.2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(sweep.status.success(), "{}", String::from_utf8_lossy(&sweep.stderr));
    let csv = std::fs::read_to_string(folder.join("open_water.csv")).unwrap();
    let kt: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(kt.len() == 2 && kt[0] > kt[1], "thrust falls with J: {kt:?}");
    let png = std::fs::read(folder.join("open_water.png")).unwrap();
    // With the hub (its sector's panels join the blade's; the loads stay the blades').
    let cap = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data/pptc_vp1304_hubcap_openwater.csv");
    let hub_case = dir.join("tiny_hub.toml");
    std::fs::write(
        &hub_case,
        format!(
            "{}[bem.hub]\nnose_cap = \"{}\"\nnose_base_x_m = -0.025\ncircumferential_panels = 4\n",
            bem_case(),
            cap.display()
        ),
    )
    .unwrap();
    let run = propwake()
        .arg("run")
        .arg(&hub_case)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let hub: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tiny_hub/summary.json")).unwrap()).unwrap();
    assert!(hub["hub"].as_bool().unwrap() && hub["n_hub_panels"].as_u64().unwrap() > 0);
    assert_eq!(
        hub["n_panels"],
        summary["n_panels"].as_u64().unwrap() - 12,
        "no root cap on a hub"
    );
    assert!(hub["KT"].as_f64().unwrap() > 0.0);
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);
    assert!(
        std::fs::read_dir(&folder)
            .unwrap()
            .all(|e| !e.unwrap().path().to_string_lossy().contains(".tmp"))
    );
}

#[test]
fn bad_bem_cases_fail_with_the_key_named() {
    let dir = scratch("bem-bad");
    let good = bem_case();
    for (name, text, needle) in [
        (
            "unit",
            good.replace("diameter_m", "diameter"),
            "unknown field `diameter`",
        ),
        ("negative", good.replace("j = 1.0", "j = -1.0"), "bem.j = -1"),
        (
            "odd",
            good.replace("chordwise_panels = 12", "chordwise_panels = 13"),
            "bem.chordwise_panels = 13",
        ),
        (
            "rake",
            good.replace("n_rps = 15.0", "n_rps = 15.0\nrake = \"sideways\""),
            "bem.rake",
        ),
        (
            "data",
            good.replace("pptc_vp1304_geometry.csv", "missing.csv"),
            "bem.geometry",
        ),
        ("method", good.replace("\"bem\"", "\"rans\""), "method = \"rans\""),
        (
            "transition-without-model",
            good.replace("n_rps = 15.0", "n_rps = 15.0\nfriction_transition_re = 5e5"),
            "bem.friction_transition_re = 500000",
        ),
        (
            "transition-negative",
            good.replace(
                "n_rps = 15.0",
                "n_rps = 15.0\nfriction = \"transitional\"\nfriction_transition_re = -1.0",
            ),
            "bem.friction_transition_re = -1",
        ),
        (
            "hub",
            format!("{good}[bem.hub]\nnose_cap = \"missing.csv\"\nnose_base_x_m = -0.025\n"),
            "bem.hub.nose_cap",
        ),
    ] {
        let case = dir.join(format!("{name}.toml"));
        std::fs::write(&case, text).unwrap();
        let o = propwake().arg("run").arg(&case).output().unwrap();
        assert!(!o.status.success(), "run {name} must fail");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{name}: {err}");
    }
    let sweep = propwake().arg("sweep").arg(dir.join("negative.toml")).output().unwrap();
    assert!(!sweep.status.success());
    let vpm = dir.join("vpm.toml");
    std::fs::write(&vpm, CASE).unwrap();
    let o = propwake().arg("sweep").arg(&vpm).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("available: \"bem\""));
    let good_case = dir.join("good.toml");
    std::fs::write(&good_case, &good).unwrap();
    let o = propwake()
        .arg("sweep")
        .arg(&good_case)
        .args(["--j", "0.8,-1"])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("advance ratio -1"));
}

/// The audit's out-of-range panel-method inputs (findings 1, 3, 4, 5, 7): each was accepted, hung,
/// aborted, panicked or blamed the wrong key; `check` and `run` now refuse each with its key.
#[test]
fn out_of_range_bem_inputs_are_refused_with_the_key_named() {
    let dir = scratch("bem-range");
    let good = bem_case();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/data");
    let geometry = std::fs::read_to_string(data.join("pptc_vp1304_geometry.csv")).unwrap();
    let with_table = |name: &str, table: String| {
        let file = dir.join(format!("{name}.csv"));
        std::fs::write(&file, table).unwrap();
        good.replace(
            &data.join("pptc_vp1304_geometry.csv").display().to_string(),
            &file.display().to_string(),
        )
    };
    let with_experiment = |name: &str, j: &str| {
        let file = dir.join(format!("{name}.csv"));
        std::fs::write(
            &file,
            format!("dataset,n_rps,J,KT,KQ10\nsmp11_table4_n15,15,{j},0.5,1.0\n"),
        )
        .unwrap();
        good.replace(
            &data.join("pptc_open_water_experiment.csv").display().to_string(),
            &file.display().to_string(),
        )
    };
    let cap = data.join("pptc_vp1304_hubcap_openwater.csv");
    let hub = |lines: &str| format!("{good}[bem.hub]\nnose_cap = \"{}\"\n{lines}\n", cap.display());
    let key = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replace(from, to)
    };
    let cases = [
        (
            "d-huge",
            key("diameter_m = 0.25", "diameter_m = 1e20"),
            "bem.diameter_m = 1e20",
        ),
        (
            "d-tiny",
            key("diameter_m = 0.25", "diameter_m = 1e-100"),
            "bem.diameter_m = 1e-100",
        ),
        (
            "revolutions",
            key("wake_revolutions = 1.0", "wake_revolutions = 1e6"),
            "bem.wake_revolutions = 1e6",
        ),
        (
            "blades",
            key("n_rps = 15.0", "n_rps = 15.0\nblades = 100000000"),
            "bem.blades = 100000000",
        ),
        (
            "blades-40",
            key("n_rps = 15.0", "n_rps = 15.0\nblades = 40"),
            "bem.blades = 40",
        ),
        (
            "blades-16",
            key("n_rps = 15.0", "n_rps = 15.0\nblades = 16"),
            "neighbouring blades intersect",
        ),
        (
            "steps",
            key(
                "wake_steps_per_revolution = 12",
                "wake_steps_per_revolution = 100000000000",
            ),
            "bem.wake_steps_per_revolution = 1e11",
        ),
        (
            "radial",
            key("radial_panels = 6", "radial_panels = 100000000000"),
            "bem.radial_panels = 100000000000",
        ),
        (
            "radial-1",
            key("radial_panels = 6", "radial_panels = 1"),
            "bem.radial_panels = 1 ",
        ),
        (
            "chordwise",
            key("chordwise_panels = 12", "chordwise_panels = 1000"),
            "bem.chordwise_panels = 1000",
        ),
        (
            "budget",
            key("chordwise_panels = 12", "chordwise_panels = 400").replace("radial_panels = 6", "radial_panels = 200"),
            "estimated memory ≤ 4 GB",
        ),
        (
            "align",
            key("align_iterations = 1", "align_iterations = 100000000000"),
            "bem.align_iterations = 1e11",
        ),
        ("n-fast", key("n_rps = 15.0", "n_rps = 1e200"), "bem.n_rps = 1e200"),
        ("n-slow", key("n_rps = 15.0", "n_rps = 1e-200"), "bem.n_rps = 1e-200"),
        ("j", key("j = 1.0", "j = 1e300"), "bem.j = 1e300"),
        ("nose-10", hub("nose_base_x_m = 10.0"), "bem.hub.nose_base_x_m = 10 "),
        (
            "nose-far",
            hub("nose_base_x_m = 1e300"),
            "bem.hub.nose_base_x_m = 1e300",
        ),
        (
            "circumferential",
            hub("nose_base_x_m = -0.025\ncircumferential_panels = 100000000000"),
            "bem.hub.circumferential_panels = 100000000000",
        ),
        (
            "cylinder",
            hub("nose_base_x_m = -0.025\ncylinder_panels = 100000000000"),
            "bem.hub.cylinder_panels = 100000000000",
        ),
        (
            "cylinder-0",
            hub("nose_base_x_m = -0.025\ncylinder_panels = 0"),
            "bem.hub.cylinder_panels = 0",
        ),
        (
            "dataset-alone",
            good.lines()
                .filter(|l| !l.starts_with("experiment"))
                .collect::<Vec<_>>()
                .join("\n")
                .replace(
                    "n_rps = 15.0",
                    "n_rps = 15.0\nexperiment_dataset = \"smp11_table4_n15\"",
                ),
            "give bem.experiment too",
        ),
        (
            "experiment-negative",
            with_experiment("negative", "-5"),
            "column `J` = -5 is not an advance ratio",
        ),
        (
            "experiment-huge",
            with_experiment("huge", "1e300"),
            "is not an advance ratio in (0, 5]",
        ),
        (
            "thick",
            with_table("thick", geometry.replace("13.5250", "1000")),
            "`tmax_mm` = 1000 mm against `c_mm` = 45 mm",
        ),
        (
            "repeated",
            with_table("repeated", geometry.replace("0.350,43.750", "0.300,37.500")),
            "station 2 (line 30) has r/R = 0.3 after 0.3",
        ),
    ];
    for (name, text, needle) in cases {
        let case = dir.join(format!("{name}.toml"));
        std::fs::write(&case, text).unwrap();
        for verb in ["check", "run"] {
            let mut command = propwake();
            command.arg(verb).arg(&case);
            if verb == "run" {
                command.arg("--out").arg(dir.join("out"));
            }
            let o = command.output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success() && err.contains(needle), "{verb} {name}: {err}");
            assert!(
                !err.contains("panicked") && !err.contains("nose_cap"),
                "{verb} {name}: {err}"
            );
        }
    }
}

/// Audit finding 2: `diameter_m` set only the radius, the table's chord, pitch, rake, thickness
/// and camber stayed in absolute mm (D = 0.1 m: K_T 0.97; D = 1 m: −0.14). The table's lengths
/// scale by D / D_table: without friction (the only Reynolds-number effect) the geometrically
/// similar propeller at the same J has the same K_T and K_Q to rounding.
#[test]
fn a_scaled_propeller_is_geometrically_similar() {
    let dir = scratch("bem-scale");
    let inviscid = bem_case().replace("n_rps = 15.0", "n_rps = 15.0\nfriction = \"off\"");
    let (_, table) = check_and_run(&dir, "table", &inviscid, "D = 0.25 m, the table's lengths × 1)");
    let small = inviscid.replace("diameter_m = 0.25", "diameter_m = 0.1");
    let (_, scaled) = check_and_run(&dir, "small", &small, "D = 0.1 m, the table's lengths × 0.4)");
    let f = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap();
    assert!((f(&table, "geometry_scale") - 1.0).abs() < 1e-15);
    assert!((f(&scaled, "geometry_scale") - 0.4).abs() < 1e-15 && (f(&scaled, "diameter_m") - 0.1).abs() < 1e-15);
    // The mesh scales by 0.4 exactly in each length; the sums round differently: a few ulps of
    // the panel count's accumulation (measured 2e-14 relative).
    for k in ["KT", "KQ10"] {
        assert!(
            (f(&scaled, k) / f(&table, k) - 1.0).abs() < 1e-10,
            "{k}: {scaled} {table}"
        );
    }
}

/// Audit findings 5 and 6: a sweep whose last point failed left its first point's blade.vtk and
/// circulation.csv beside the previous sweep's open_water.csv and summary.json, and J = 1e300
/// failed as an "invalid wake" naming neither J nor the point; `--j -1` was a clap error.
#[test]
fn a_failed_sweep_writes_nothing_and_names_its_advance_ratio() {
    let dir = scratch("bem-sweep");
    let case = dir.join("prop.toml");
    std::fs::write(&case, bem_case()).unwrap();
    let out = dir.join("out");
    let folder = out.join("prop");
    let sweep = |js: &str| {
        propwake()
            .arg("sweep")
            .arg(&case)
            .arg("--j")
            .arg(js)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    assert!(sweep("0.8,1.2").status.success());
    let csv = std::fs::read(folder.join("open_water.csv")).unwrap();
    let summary = std::fs::read(folder.join("summary.json")).unwrap();
    for (js, needle) in [
        ("1.0,1e300", "advance ratio 1e300"),
        ("-1", "advance ratio -1 is invalid"),
    ] {
        let o = sweep(js);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{js}: {err}");
    }
    assert!(!folder.join("blade.vtk").exists() && !folder.join("circulation.csv").exists());
    assert!(std::fs::read(folder.join("open_water.csv")).unwrap() == csv);
    assert!(std::fs::read(folder.join("summary.json")).unwrap() == summary);
}

/// Audit finding 4: η was reported (0.52) with K_T and K_Q both negative, and a one-panel radial
/// mesh's K_T of the wrong sign came without a word. Past zero thrust η is null with a warning;
/// a radial mesh coarser than 12 panels is flagged in `warnings`.
#[test]
fn an_undefined_efficiency_and_a_coarse_mesh_are_flagged() {
    let dir = scratch("bem-flags");
    let (_, summary) = check_and_run(&dir, "fast", &bem_case().replace("j = 1.0", "j = 2.2"), "fast: bem");
    assert!(
        summary["KT"].as_f64().unwrap() < 0.0 && summary["eta"].is_null(),
        "{summary}"
    );
    let warnings: Vec<&str> = summary["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap())
        .collect();
    assert!(
        warnings.iter().any(|w| w.starts_with("eta is undefined")),
        "{warnings:?}"
    );
    assert!(
        warnings.iter().any(|w| w.starts_with("radial_panels = 6 is coarse")),
        "{warnings:?}"
    );
}

/// `propwake ring` takes a negative core size as a value and names it (clap read `-1` as an
/// unknown flag); a small ring with the defaults runs.
#[test]
fn ring_reports_a_bad_core_size_by_value() {
    let o = propwake()
        .args(["ring", "--particles", "200", "--sigma", "-1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("invalid core size -1"), "{err}");
    let o = propwake().args(["ring", "--particles", "200"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
