//! Case files (DESIGN §5.5): TOML in user units, with the unit in each key's name, validated into a
//! typed [`VpmCase`] in SI units. Unknown keys are rejected (serde's `deny_unknown_fields` names the
//! key and lists the valid ones), and every non-physical value is reported with its key.
//!
//! A particle-method case (`method = "vpm"`):
//!
//! ```toml
//! method = "vpm"
//! [vpm]
//! steps = 100
//! dt_s = 0.01
//! scheme = "rk3"             # euler | rk2 | rk3
//! stretching = "classic"     # off | classic | transpose | mixed
//! viscosity_m2_s = 0.0       # 0: inviscid (no PSE)
//! subgrid_cs = 0.0           # Cottet's subgrid model, Smagorinsky-equivalent C_s (0: off)
//! fmm_tolerance = 1e-6       # relative L2 error of u and ∇u
//! # fmm_order = 12           # instead of the tolerance: a fixed setting (bitwise repeatable runs)
//! # fmm_theta = 0.5          #   its opening angle (default 0.5)
//! # fmm_leaf_size = 64       #   and leaf size (default 64)
//! h_m = 0.025                # lattice spacing of the scene's particles
//! sigma_over_h = 1.2         # particle core σ = sigma_over_h · h
//! output_every = 10          # VTK frame every so many steps (0: none)
//! remesh_every = 0           # M4′ redistribution every so many steps (0: never)
//! remesh_threshold = 1e-4    # drop lattice nodes below this fraction of the largest |α|
//! remesh_start_m = -1e300    # redistribute only at or behind this axial coordinate
//! delete_behind_m = 1e300    # delete particles beyond this axial coordinate
//! relax_time_s = 0.0         # divergence relaxation time τ (0: off; needs stretching)
//! [[vpm.rings]]
//! radius_m = 1.0
//! circulation_m2_s = 1.0
//! core_m = 0.05              # effective Gaussian core σ_eff of the ring
//! centre_m = [0.0, 0.0, 0.0]
//! axis = [0.0, 0.0, 1.0]
//! [vpm.images]               # optional: the scene is one sector of a Z-fold arrangement
//! rotational = 3
//! axis = [0.0, 0.0, 1.0]
//! ```
//!
//! Checked before any particle is made: `name` (if given) is one folder name, so the outputs stay
//! in `out/<name>/`; `[x, y, z]` keys take exactly three numbers, directions of any scale; each
//! ring's sampled core (3σ_c) fits inside its radius and, with images, the ring inside one sector
//! of 360°/Z (its copies would overlap it); the scene has at most 3·10⁷ particles (about
//! (2πR/h)·π(3σ_c/h)² per ring) and Z × that at most 3·10⁸ sources, Z ≤ 1000; `fmm_tolerance` is
//! at least 1e-12 (what orders up to 20 reach in f64); circulations are within ±1e140 m²/s, and
//! the rings with the free stream's drift over the run (|U∞|·dt·steps) within 1e140 m of the
//! origin (the engine bounds coordinates and strengths at 1e150).
//!
//! A panel-method case (`method = "bem"`: the propeller in open water, DESIGN §5.2); file paths
//! are relative to the case file. The ranges in the comments are checked (by `propwake check`
//! too); beyond them a key is refused with its name:
//!
//! ```toml
//! method = "bem"
//! [bem]
//! geometry = "../data/pptc_vp1304_geometry.csv"  # radial table (columns of BladeTable::load)
//! diameter_m = 0.25           # 1e-3 to 1e3; the table's lengths are scaled by D / D_table
//! blades = 5                  # 1 to 20, and neighbouring blades must not intersect
//! section = "naca66mod-a08"   # the built-in section family
//! rake = "downstream"         # how the table's rake column reads: downstream | upstream
//! tip_r_R = 0.99              # tip cut, in (0.5, 1]
//! chordwise_panels = 60       # around the section (even, 4 to 400)
//! radial_panels = 25          # 2 to 200 (below 12: a warning in summary.json)
//! j = 1.0                     # advance ratio in (0, 5] (propwake sweep overrides it)
//! n_rps = 15.0                # with a tip speed π n D of 1e-3 to 1500 m/s
//! density_kg_m3 = 998.0
//! viscosity_m2_s = 1.0e-6
//! friction = "schlichting"    # off | schlichting | schlichting-as-printed | transitional
//! friction_transition_re = 5e5  # only with "transitional": Re_x of the laminar–turbulent switch
//! wake_revolutions = 3.0      # 0.05 to 20
//! wake_steps_per_revolution = 30  # 4 to 360
//! wake_first_step = 0.1       # the first wake step as a fraction of the full one, in (0, 1]
//! wake_pitch_blend = 0.5      # initial wake pitch: 0 = V_A/n … 1 = the geometric pitch
//! align_iterations = 4        # wake alignment, 0 to 20 (0: the initial pitch is kept)
//! kutta = "linear"            # linear (Morino) | pressure (iterative, equal trailing-edge pressures)
//! experiment = "../data/pptc_open_water_experiment.csv"  # optional: compared and plotted
//! experiment_dataset = "smp11_table4_n15"  # only with experiment (the default dataset)
//! [bem.hub]                   # optional: a hub of the root's radius (blades-only loads)
//! nose_cap = "../data/pptc_vp1304_hubcap_openwater.csv"  # columns x_mm (base → tip), r_mm
//! nose_base_x_m = -0.025      # axial position of the cap's base (x downstream, not scaled):
//!                             # upstream of the root's leading edge, by at most one diameter
//! circumferential_panels = 8  # across one blade's sector, 2 to 100
//! cylinder_panels = 3         # between the cap and the root's leading edge, 1 to 100
//! aft_revolutions = 1.0       # hub length behind the blades, in turns of the wake's root line
//! ```
//!
//! **Scale.** The geometry table describes one propeller, of diameter D_table = 2 r_mm / r_R
//! (its `r_mm` column). A `diameter_m` other than D_table gives the geometrically similar
//! propeller: every tabulated length (chord, pitch, rake, thickness, camber, and the nose cap's
//! profile) is multiplied by D / D_table, reported as `geometry_scale` in summary.json. At the
//! table's own diameter the scale is exactly 1.
//!
//! **Size.** Besides each key's range, the whole problem must fit an estimated 4 GB
//! ([`crate::bem::openwater::footprint`]: 48 N² bytes for the dense matrices of the N body panels
//! of a blade, plus every blade's copy of each body and wake panel).

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;
use vortex_fmm::{Accuracy, FmmParams, Images, ParamError, Vec3};

use crate::bem::openwater::{
    Friction, MAX_ADVANCE_RATIO, MEMORY_BUDGET_BYTES, MIN_RADIAL_PANELS, OpenWater, footprint,
};
use crate::bem::readable;
use crate::bem::solve::Kutta;
use crate::geometry::hub::Hub;
use crate::geometry::propeller::{Blade, BladeTable, GeometryError, RakeSign};
use crate::geometry::section::Naca66a08;
use crate::vpm::scenes::Ring;
use crate::vpm::{Physics, Scheme, Stretching};

/// A problem with a case file, naming the file and the key.
#[derive(Debug, Error)]
pub enum CaseError {
    /// The file cannot be read.
    #[error("cannot read case file {path}: {source}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML does not parse or has unknown keys or wrong types.
    #[error("case file {path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the key and the line).
        message: String,
    },
    /// A data file named by the case cannot be read or parsed.
    #[error("case file {path}: {key} = {file}: {message}")]
    DataFile {
        /// The case file.
        path: PathBuf,
        /// The key that names the data file.
        key: &'static str,
        /// The data file.
        file: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A value is out of its physical range.
    #[error("case file {path}: {key} = {value} is invalid: {hint}")]
    Value {
        /// The file.
        path: PathBuf,
        /// The key, e.g. `vpm.dt_s`.
        key: String,
        /// The value as written.
        value: String,
        /// What is allowed.
        hint: &'static str,
    },
    /// A method this version does not know, or a case of another method than the caller's.
    #[error("case file {path}: method = \"{method}\" is not available here (available: {available})")]
    Method {
        /// The file.
        path: PathBuf,
        /// What the caller accepts.
        available: &'static str,
        /// The method.
        method: String,
    },
}

/// The error for `key` = `value` of the case file `path`, with what is allowed.
fn value_error(path: &Path, key: &str, value: String, hint: &'static str) -> CaseError {
    CaseError::Value {
        path: path.to_path_buf(),
        key: key.to_string(),
        value,
        hint,
    }
}

/// The error for a case of `method` without its `[method]` table.
fn missing_table(path: &Path, method: &str) -> CaseError {
    value_error(
        path,
        method,
        "(missing)".into(),
        "the method's table is required: [vpm] for method = \"vpm\", [bem] for method = \"bem\"",
    )
}

/// The case's output folder name: `name` if given, else the file stem; one plain folder name
/// (letters, digits, `_`, `-`, `+`, `.`; not starting with `.`), so that the outputs stay inside
/// the output folder (`"../x"`, `"/tmp/x"`, `""` or `"a/b"` would write elsewhere).
fn case_name(path: &Path, name: Option<&str>, stem: &str) -> Result<String, CaseError> {
    let name = name.unwrap_or(stem);
    let plain = |c: char| c.is_ascii_alphanumeric() || "_-+.".contains(c);
    if name.is_empty() || name.starts_with('.') || !name.chars().all(plain) {
        return Err(value_error(
            path,
            "name",
            format!("{name:?}"),
            "one folder name of letters, digits, '_', '-', '+' and '.', not starting with '.' (the \
             outputs go to out/<name>/)",
        ));
    }
    Ok(name.to_string())
}

/// Three numbers `[x, y, z]`, exactly: serde's fixed-size arrays would accept a longer TOML array
/// and drop the rest.
fn exactly_three<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    <[f64; 3]>::try_from(v.as_slice())
        .map_err(|_| serde::de::Error::invalid_length(v.len(), &"three numbers [x, y, z]"))
}

/// `x` if it is a finite number > 0, else the error `bad()`.
fn positive_or(x: f64, bad: impl FnOnce() -> CaseError) -> Result<f64, CaseError> {
    if x.is_finite() && x > 0.0 { Ok(x) } else { Err(bad()) }
}

/// `x` if it is finite and > 0, else the value error of `key` in the case file at `path`.
fn positive_key(path: &Path, key: &str, x: f64, hint: &'static str) -> Result<f64, CaseError> {
    positive_or(x, || value_error(path, key, x.to_string(), hint))
}

impl CaseError {
    /// The data file `file` named by `key` of the case file `path` failed to load.
    fn from_geometry(path: &Path, key: &'static str, file: &Path, e: GeometryError) -> Self {
        CaseError::DataFile {
            path: path.to_path_buf(),
            key,
            file: file.to_path_buf(),
            message: match e {
                GeometryError::Unreadable { source, .. } => source.to_string(),
                GeometryError::Format { message, .. } => message,
            },
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CaseFile {
    method: String,
    name: Option<String>,
    vpm: Option<VpmFile>,
    bem: Option<BemFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)] // `tip_r_R`: r/R as the tables write it
struct BemFile {
    geometry: PathBuf,
    diameter_m: f64,
    #[serde(default = "default_blades")]
    blades: usize,
    #[serde(default = "default_section")]
    section: String,
    #[serde(default = "default_rake")]
    rake: String,
    #[serde(default = "default_tip")]
    tip_r_R: f64,
    #[serde(default = "default_chordwise")]
    chordwise_panels: usize,
    #[serde(default = "default_radial")]
    radial_panels: usize,
    j: f64,
    n_rps: f64,
    #[serde(default = "default_density")]
    density_kg_m3: f64,
    #[serde(default = "default_water_viscosity")]
    viscosity_m2_s: f64,
    #[serde(default = "default_friction")]
    friction: String,
    #[serde(default)]
    friction_transition_re: Option<f64>,
    #[serde(default)]
    wake_revolutions: Option<f64>,
    #[serde(default)]
    wake_steps_per_revolution: Option<usize>,
    #[serde(default)]
    wake_first_step: Option<f64>,
    #[serde(default)]
    wake_pitch_blend: Option<f64>,
    #[serde(default)]
    align_iterations: Option<usize>,
    #[serde(default)]
    kutta: Option<String>,
    experiment: Option<PathBuf>,
    experiment_dataset: Option<String>,
    hub: Option<HubFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct HubFile {
    nose_cap: PathBuf,
    nose_base_x_m: f64,
    #[serde(default = "default_hub_circumferential")]
    circumferential_panels: usize,
    #[serde(default = "default_hub_cylinder")]
    cylinder_panels: usize,
    #[serde(default = "default_hub_aft")]
    aft_revolutions: f64,
}

fn default_hub_circumferential() -> usize {
    8
}
fn default_hub_cylinder() -> usize {
    3
}
fn default_hub_aft() -> f64 {
    1.0
}

fn default_blades() -> usize {
    5
}
fn default_section() -> String {
    "naca66mod-a08".into()
}
fn default_rake() -> String {
    "downstream".into()
}
fn default_tip() -> f64 {
    0.99
}
fn default_chordwise() -> usize {
    60
}
fn default_radial() -> usize {
    25
}
fn default_density() -> f64 {
    998.0
}
fn default_water_viscosity() -> f64 {
    1.0e-6
}
/// Re_x of the laminar–turbulent transition when a case asks for transitional friction without
/// giving it: the flat plate's classical value.
const DEFAULT_TRANSITION_RE: f64 = 5e5;

fn default_friction() -> String {
    "schlichting".into()
}
fn default_dataset() -> String {
    "smp11_table4_n15".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct VpmFile {
    steps: usize,
    dt_s: f64,
    #[serde(default = "default_scheme")]
    scheme: String,
    #[serde(default = "default_stretching")]
    stretching: String,
    #[serde(default)]
    viscosity_m2_s: f64,
    #[serde(default)]
    subgrid_cs: f64,
    fmm_tolerance: Option<f64>,
    fmm_order: Option<usize>,
    fmm_theta: Option<f64>,
    fmm_leaf_size: Option<usize>,
    h_m: f64,
    #[serde(default = "default_overlap")]
    sigma_over_h: f64,
    #[serde(default)]
    output_every: usize,
    #[serde(default)]
    remesh_every: usize,
    #[serde(default = "default_threshold")]
    remesh_threshold: f64,
    #[serde(default = "default_far_behind")]
    remesh_start_m: f64,
    #[serde(default = "default_far_ahead")]
    delete_behind_m: f64,
    #[serde(default)]
    relax_time_s: f64,
    #[serde(default, deserialize_with = "exactly_three")]
    freestream_m_s: [f64; 3],
    rings: Vec<RingFile>,
    images: Option<ImagesFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RingFile {
    radius_m: f64,
    circulation_m2_s: f64,
    core_m: f64,
    #[serde(default, deserialize_with = "exactly_three")]
    centre_m: [f64; 3],
    #[serde(default = "default_axis", deserialize_with = "exactly_three")]
    axis: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ImagesFile {
    rotational: usize,
    #[serde(default = "default_axis", deserialize_with = "exactly_three")]
    axis: [f64; 3],
    #[serde(default, deserialize_with = "exactly_three")]
    origin_m: [f64; 3],
}

fn default_scheme() -> String {
    "rk3".into()
}
fn default_stretching() -> String {
    "classic".into()
}
/// The FMM tolerance when a case gives neither `fmm_tolerance` nor a fixed setting.
const DEFAULT_TOLERANCE: f64 = 1e-6;
/// The smallest `fmm_tolerance`: the order cap of 20 in f64 reaches about 1e-12 in u and 1e-11 in
/// ∇u (validation/README.md), so a smaller request could only fail its checks.
const MIN_TOLERANCE: f64 = 1e-12;
/// The most particles a scene may start with: about 10 GB for the particles, the FMM's workspace
/// and the integrator's registers (a typo in `h_m` otherwise exhausts the memory before any
/// message).
const MAX_PARTICLES: f64 = 3e7;
/// The most rotational copies, and the most sources (copies included) an evaluation may have.
const MAX_ROTATIONAL: usize = 1000;
const MAX_SOURCES: f64 = 3e8;
fn default_overlap() -> f64 {
    1.2
}
fn default_threshold() -> f64 {
    1e-4
}
fn default_far_behind() -> f64 {
    f64::NEG_INFINITY
}
fn default_far_ahead() -> f64 {
    f64::INFINITY
}
fn default_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// A validated case of either method.
#[derive(Clone, Debug)]
pub enum Case {
    /// Free vortex particles.
    Vpm(VpmCase),
    /// A propeller in open water by the panel method.
    Bem(BemCase),
}

impl Case {
    /// Reads and validates a case file of any method.
    ///
    /// # Errors
    /// [`CaseError`] naming the file and the key.
    pub fn load(path: &Path) -> Result<Self, CaseError> {
        let text = std::fs::read_to_string(path).map_err(|source| CaseError::Unreadable {
            path: path.to_path_buf(),
            source,
        })?;
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("case").to_string();
        let file: CaseFile = toml::from_str(&text).map_err(|e| CaseError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        case_name(path, file.name.as_deref(), &stem)?;
        match file.method.as_str() {
            "vpm" => VpmCase::parse(&text, path, &stem).map(Case::Vpm),
            "bem" => BemCase::from_file(file, path, &stem).map(Case::Bem),
            _ => Err(CaseError::Method {
                path: path.to_path_buf(),
                available: "\"vpm\", \"bem\"",
                method: file.method,
            }),
        }
    }

    /// The case's name (its folder under `out/`).
    pub fn name(&self) -> &str {
        match self {
            Case::Vpm(c) => &c.name,
            Case::Bem(c) => &c.name,
        }
    }
}

/// A validated panel-method open-water case, in SI units.
#[derive(Clone, Debug)]
pub struct BemCase {
    /// The case's name (the file stem unless `name` is given): the folder under `out/`.
    pub name: String,
    /// The blade's radial table.
    pub table: BladeTable,
    /// Where the table was read from.
    pub geometry: PathBuf,
    /// Reading of the table's rake column.
    pub rake_sign: RakeSign,
    /// Tip cut (r/R).
    pub tip: f64,
    /// Panels per side of the section (half of `chordwise_panels`).
    pub n_half: usize,
    /// Radial panels.
    pub n_radial: usize,
    /// Operating point and numerical settings.
    pub open_water: OpenWater,
    /// The open-water experiment (J, K_T, 10K_Q) to compare with, if given.
    pub experiment: Option<Vec<(f64, f64, f64)>>,
    /// The hub, if modelled.
    pub hub: Option<Hub>,
}

impl BemCase {
    /// Reads and validates a panel-method case file.
    ///
    /// # Errors
    /// [`CaseError`] naming the file and the key.
    pub fn load(path: &Path) -> Result<Self, CaseError> {
        match Case::load(path)? {
            Case::Bem(c) => Ok(c),
            Case::Vpm(_) => Err(CaseError::Method {
                path: path.to_path_buf(),
                available: "\"bem\"",
                method: "vpm".into(),
            }),
        }
    }

    fn from_file(file: CaseFile, path: &Path, stem: &str) -> Result<Self, CaseError> {
        let bad = |key: &str, value: String, hint: &'static str| value_error(path, key, value, hint);
        let b = file.bem.ok_or_else(|| missing_table(path, "bem"))?;
        let (diameter, open_water) = operating_point(&b, path)?;
        let rake_sign = match b.rake.as_str() {
            "downstream" => RakeSign::PffDownstream,
            "upstream" => RakeSign::PffUpstream,
            _ => return Err(bad("bem.rake", b.rake, "\"downstream\" or \"upstream\"")),
        };
        if !(b.tip_r_R > 0.5 && b.tip_r_R <= 1.0) {
            return Err(bad("bem.tip_r_R", b.tip_r_R.to_string(), "a tip cut r/R in (0.5, 1]"));
        }
        if b.chordwise_panels < 4 || b.chordwise_panels % 2 != 0 || b.chordwise_panels > MAX_CHORDWISE_PANELS {
            return Err(bad(
                "bem.chordwise_panels",
                b.chordwise_panels.to_string(),
                "an even number from 4 to 400 of panels around the section (the paper: 60)",
            ));
        }
        if !(MIN_RADIAL_PANELS..=MAX_RADIAL_PANELS).contains(&b.radial_panels) {
            return Err(bad(
                "bem.radial_panels",
                b.radial_panels.to_string(),
                "2 to 200 radial panels (one strip gives K_T of the wrong sign; the paper: 25)",
            ));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let geometry = base.join(&b.geometry);
        let table = BladeTable::load(&geometry, 0.5 * diameter)
            .map_err(|e| CaseError::from_geometry(path, "bem.geometry", &geometry, e))?;
        let blade = Blade {
            table: &table,
            section: &Naca66a08,
            rake_sign,
            tip: b.tip_r_R,
        };
        if let Some(r_r) = blade.first_overlap(open_water.blades) {
            return Err(bad(
                "bem.blades",
                format!(
                    "{} (neighbouring blades intersect at r/R = {r_r:.3})",
                    open_water.blades
                ),
                "fewer blades: each blade's sections must clear its neighbours'",
            ));
        }
        let experiment = match &b.experiment {
            None => {
                if let Some(dataset) = &b.experiment_dataset {
                    return Err(bad(
                        "bem.experiment_dataset",
                        format!("\"{dataset}\""),
                        "a dataset of the table that bem.experiment names: give bem.experiment too, or no dataset",
                    ));
                }
                None
            }
            Some(file) => {
                let file = base.join(file);
                let data_error = |message: String| CaseError::DataFile {
                    path: path.to_path_buf(),
                    key: "bem.experiment",
                    file: file.clone(),
                    message,
                };
                let text = std::fs::read_to_string(&file).map_err(|e| data_error(e.to_string()))?;
                let dataset = b.experiment_dataset.clone().unwrap_or_else(default_dataset);
                Some(read_experiment(&text, &dataset).map_err(data_error)?)
            }
        };
        let n_half = b.chordwise_panels / 2;
        let hub = match &b.hub {
            None => None,
            Some(h) => Some(hub_of(h, &blade, n_half, &open_water, path)?),
        };
        let size = footprint(n_half, b.radial_panels, &open_water, hub.as_ref());
        if !(size.bytes <= MEMORY_BUDGET_BYTES) {
            return Err(bad(
                "bem.chordwise_panels × bem.radial_panels (with the wake, the blades and the hub)",
                format!(
                    "{} × {}: about {} body and {} wake panels per blade, {} blades, {:.1} GB",
                    b.chordwise_panels,
                    b.radial_panels,
                    size.n_body,
                    size.n_wake,
                    open_water.blades,
                    size.bytes * 1e-9
                ),
                "an estimated memory ≤ 4 GB (48 N² bytes for the dense matrices of N body panels, and each \
                 blade's copy of every body and wake panel): fewer panels, a shorter wake or fewer blades",
            ));
        }
        Ok(Self {
            name: case_name(path, file.name.as_deref(), stem)?,
            hub,
            geometry,
            rake_sign,
            tip: b.tip_r_R,
            n_half,
            n_radial: b.radial_panels,
            open_water,
            experiment,
            table,
        })
    }
}

/// The smallest and largest propeller diameters accepted (m): a 1 mm model to a 1 km rotor spans
/// every marine propeller with room, and keeps the panels' areas and the loads' D⁵ far from
/// double precision's under- and overflow.
const DIAMETER_RANGE_M: (f64, f64) = (1e-3, 1e3);

/// The slowest and fastest blade tip speeds π n D accepted (m/s): beyond water's speed of sound
/// (1500 m/s) the flow is not incompressible, and a tip creeping at under 1 mm/s gives pressures
/// whose squares underflow.
const TIP_SPEED_RANGE_M_S: (f64, f64) = (1e-3, 1500.0);

/// The most blades a case may have (ship propellers have 2 to 7, ducted thrusters up to about
/// 11); each blade adds an image copy of every panel to the influence sums.
const MAX_BLADES: usize = 20;

/// The most panels around a section (the paper: 60).
const MAX_CHORDWISE_PANELS: usize = 400;

/// The most radial panels (the paper: 25).
const MAX_RADIAL_PANELS: usize = 200;

/// The largest distance from the origin a particle may reach over a run (m): ten decades inside
/// the engine's coordinate bound `vortex_fmm::sources::MAX_COORDINATE` = 1e150, for the ring's
/// sampled cross-section and the velocities the particles induce on top of the free stream.
const MAX_REACH_M: f64 = 1e140;

/// The largest ring circulation (m²/s): the particles' strengths Γ·(length) must stay well inside
/// the engine's bound `vortex_fmm::sources::MAX_STRENGTH` = 1e150.
const MAX_CIRCULATION_M2_S: f64 = 1e140;

/// The longest wake in revolutions (K_T changes little beyond 3).
const MAX_WAKE_REVOLUTIONS: f64 = 20.0;

/// The most wake panels per revolution (a step of 1°).
const MAX_WAKE_STEPS_PER_REVOLUTION: usize = 360;

/// The most wake-alignment iterations (K_T settles to 0.1 % after 4).
const MAX_ALIGN_ITERATIONS: usize = 20;

/// The most hub panels across a blade's sector, and along its cylinder ahead of the blades.
const MAX_HUB_PANELS: usize = 100;

/// How far upstream of the blade root's leading edge the hub's nose cap may begin, in diameters.
const MAX_NOSE_OFFSET_D: f64 = 1.0;

/// The propeller's diameter and the operating point and numerical settings of the `[bem]` table
/// `b` of the case file `path`, each key checked against its range.
fn operating_point(b: &BemFile, path: &Path) -> Result<(f64, OpenWater), CaseError> {
    let bad = |key: &str, value: String, hint: &'static str| value_error(path, key, value, hint);
    let positive = |key: &str, x: f64, hint: &'static str| positive_key(path, key, x, hint);
    let diameter = positive("bem.diameter_m", b.diameter_m, "a propeller diameter > 0 in metres")?;
    if !(DIAMETER_RANGE_M.0..=DIAMETER_RANGE_M.1).contains(&diameter) {
        return Err(bad(
            "bem.diameter_m",
            readable(diameter),
            "a propeller diameter from 1e-3 to 1e3 metres",
        ));
    }
    let j = positive("bem.j", b.j, "an advance ratio J = V_A/(nD) in (0, 5]")?;
    if !(j <= MAX_ADVANCE_RATIO) {
        return Err(bad(
            "bem.j",
            readable(j),
            "an advance ratio J = V_A/(nD) in (0, 5] (MAX_ADVANCE_RATIO: beyond zero thrust of any propeller)",
        ));
    }
    let n_rps = positive("bem.n_rps", b.n_rps, "a rotation rate > 0 in revolutions per second")?;
    let tip_speed = std::f64::consts::PI * n_rps * diameter;
    if !(TIP_SPEED_RANGE_M_S.0..=TIP_SPEED_RANGE_M_S.1).contains(&tip_speed) {
        return Err(bad(
            "bem.n_rps",
            format!("{} (tip speed π n D = {} m/s)", readable(n_rps), readable(tip_speed)),
            "a rotation rate whose tip speed π n D lies between 1e-3 and 1500 m/s (water's speed of sound)",
        ));
    }
    let rho = positive(
        "bem.density_kg_m3",
        b.density_kg_m3,
        "a density > 0 in kg/m³ (water: 998)",
    )?;
    let nu = positive(
        "bem.viscosity_m2_s",
        b.viscosity_m2_s,
        "a kinematic viscosity > 0 in m²/s (water: 1.0e-6)",
    )?;
    if !(1..=MAX_BLADES).contains(&b.blades) {
        return Err(bad("bem.blades", b.blades.to_string(), "1 to 20 blades"));
    }
    if b.section != "naca66mod-a08" {
        return Err(bad(
            "bem.section",
            b.section.clone(),
            "\"naca66mod-a08\" (NACA 66 (mod) thickness with the a = 0.8 mean line)",
        ));
    }
    let friction = match b.friction.as_str() {
        "off" => Friction::Off,
        "schlichting" => Friction::Schlichting,
        "schlichting-as-printed" => Friction::SchlichtingAsPrinted,
        "transitional" => Friction::Transitional {
            re_transition: b.friction_transition_re.unwrap_or(DEFAULT_TRANSITION_RE),
        },
        _ => {
            return Err(bad(
                "bem.friction",
                b.friction.clone(),
                "\"off\", \"schlichting\", \"schlichting-as-printed\" or \"transitional\"",
            ));
        }
    };
    if let Some(re) = b.friction_transition_re {
        if !matches!(friction, Friction::Transitional { .. }) {
            return Err(bad(
                "bem.friction_transition_re",
                re.to_string(),
                "friction = \"transitional\" with it (the other models have no transition), or no such key",
            ));
        }
        positive(
            "bem.friction_transition_re",
            re,
            "a Reynolds number > 0 (a flat plate: about 5e5)",
        )?;
    }
    let defaults = OpenWater::default();
    let open_water = OpenWater {
        j,
        n_rps,
        blades: b.blades,
        rho,
        nu,
        friction,
        revolutions: b.wake_revolutions.unwrap_or(defaults.revolutions),
        steps_per_revolution: b.wake_steps_per_revolution.unwrap_or(defaults.steps_per_revolution),
        wake_first_step: b.wake_first_step.unwrap_or(defaults.wake_first_step),
        wake_pitch_blend: b.wake_pitch_blend.unwrap_or(defaults.wake_pitch_blend),
        align_iterations: b.align_iterations.unwrap_or(defaults.align_iterations),
        kutta: match b.kutta.as_deref() {
            None | Some("linear") => Kutta::Linear,
            Some("pressure") => Kutta::Pressure { iterations: 10 },
            Some(other) => {
                return Err(bad(
                    "bem.kutta",
                    other.to_string(),
                    "\"linear\" (Morino's condition) or \"pressure\" (iterative, equal trailing-edge pressures)",
                ));
            }
        },
    };
    let ow = &open_water;
    for (key, value, ok, hint) in [
        (
            "bem.wake_revolutions",
            ow.revolutions,
            (0.05..=MAX_WAKE_REVOLUTIONS).contains(&ow.revolutions),
            "a wake length from 0.05 to 20 turns, typically 2 to 5",
        ),
        (
            "bem.wake_steps_per_revolution",
            ow.steps_per_revolution as f64,
            (4..=MAX_WAKE_STEPS_PER_REVOLUTION).contains(&ow.steps_per_revolution),
            "4 to 360 wake panels per turn, typically 20 to 40",
        ),
        (
            "bem.wake_first_step",
            ow.wake_first_step,
            ow.wake_first_step > 0.0 && ow.wake_first_step <= 1.0,
            "a fraction in (0, 1] of the full wake step, typically 0.1",
        ),
        (
            "bem.wake_pitch_blend",
            ow.wake_pitch_blend,
            (0.0..=1.0).contains(&ow.wake_pitch_blend),
            "between 0 (the inflow's V_A/n) and 1 (the geometric pitch)",
        ),
        (
            "bem.align_iterations",
            ow.align_iterations as f64,
            ow.align_iterations <= MAX_ALIGN_ITERATIONS,
            "0 to 20 wake-alignment iterations (K_T settles to 0.1 % after 4)",
        ),
    ] {
        if !ok {
            return Err(bad(key, readable(value), hint));
        }
    }
    Ok((diameter, open_water))
}

/// The hub of the `[bem.hub]` table `h` of the case file `path`, around `blade` meshed with
/// `n_half` panels per side: its nose cap scaled with the blade ([`BladeTable::scale`]), its base
/// between the root's leading edge and [`MAX_NOSE_OFFSET_D`] diameters upstream of it.
fn hub_of(
    h: &HubFile,
    blade: &Blade<'_, Naca66a08>,
    n_half: usize,
    ow: &OpenWater,
    path: &Path,
) -> Result<Hub, CaseError> {
    let bad = |key: &str, value: String, hint: &'static str| value_error(path, key, value, hint);
    let table = blade.table;
    let front = blade
        .section_ring(table.r_r[0], n_half)
        .iter()
        .map(|p| p.x)
        .fold(f64::INFINITY, f64::min);
    let diameter = 2.0 * table.radius;
    if !(h.nose_base_x_m < front && h.nose_base_x_m >= front - MAX_NOSE_OFFSET_D * diameter) {
        return Err(bad(
            "bem.hub.nose_base_x_m",
            format!(
                "{} (the root's leading edge is at x = {front:.5} m)",
                readable(h.nose_base_x_m)
            ),
            "the axial position in metres (x downstream) of the nose cap's base: upstream of the blade \
             root's leading edge, by at most one propeller diameter",
        ));
    }
    for (key, value, least) in [
        ("bem.hub.circumferential_panels", h.circumferential_panels, 2),
        ("bem.hub.cylinder_panels", h.cylinder_panels, 1),
    ] {
        if !(least..=MAX_HUB_PANELS).contains(&value) {
            return Err(bad(
                key,
                value.to_string(),
                "hub panels: 2 to 100 across a blade's sector (8 is usually enough), 1 to 100 along the \
                 cylinder ahead of the blades (3 is usually enough)",
            ));
        }
    }
    if !(h.aft_revolutions > 0.0 && h.aft_revolutions <= ow.revolutions) {
        return Err(bad(
            "bem.hub.aft_revolutions",
            h.aft_revolutions.to_string(),
            "a hub length behind the blades in (0, wake_revolutions] turns of the wake",
        ));
    }
    let file = path.parent().unwrap_or(Path::new(".")).join(&h.nose_cap);
    let nose = Hub::nose_from_scaled_table(&file, h.nose_base_x_m, table.scale)
        .map_err(|e| CaseError::from_geometry(path, "bem.hub.nose_cap", &file, e))?;
    Ok(Hub {
        nose,
        circumferential: h.circumferential_panels,
        cylinder_panels: h.cylinder_panels,
        aft_revolutions: h.aft_revolutions,
    })
}

/// The rows (J, K_T, 10K_Q) of `dataset` in an open-water table with the columns of
/// `pptc_open_water_experiment.csv` (dataset, n_rps, J, KT, KQ10, …; `#` lines are comments):
/// finite numbers, J in (0, [`MAX_ADVANCE_RATIO`]].
fn read_experiment(text: &str, dataset: &str) -> Result<Vec<(f64, f64, f64)>, String> {
    let mut lines = text
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty());
    let header: Vec<&str> = lines.next().ok_or("no header row")?.split(',').map(str::trim).collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|c| *c == name)
            .ok_or(format!("missing column `{name}` (have: {})", header.join(", ")))
    };
    let (c_set, c_j, c_kt, c_kq) = (col("dataset")?, col("J")?, col("KT")?, col("KQ10")?);
    let mut rows = Vec::new();
    for line in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.get(c_set) != Some(&dataset) {
            continue;
        }
        let value = |c: usize| -> Result<f64, String> {
            cells
                .get(c)
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or(format!("row `{line}`: column `{}` is not a number", header[c]))
        };
        let j = value(c_j)?;
        if !(j > 0.0 && j <= MAX_ADVANCE_RATIO) {
            return Err(format!(
                "row `{line}`: column `J` = {j} is not an advance ratio in (0, {MAX_ADVANCE_RATIO}]"
            ));
        }
        rows.push((j, value(c_kt)?, value(c_kq)?));
    }
    if rows.is_empty() {
        return Err(format!(
            "no rows of dataset `{dataset}` (the key bem.experiment_dataset)"
        ));
    }
    Ok(rows)
}

/// A validated particle-method case, in SI units.
#[derive(Clone, Debug)]
pub struct VpmCase {
    /// The case's name (the file stem unless `name` is given): the folder under `out/`.
    pub name: String,
    /// Steps to run.
    pub steps: usize,
    /// Time step (s).
    pub dt: f64,
    /// Integrator.
    pub scheme: Scheme,
    /// Physics (stretching, viscosity, free stream).
    pub physics: Physics,
    /// FMM tolerance (used unless `fmm_fixed` is given).
    pub fmm_tolerance: f64,
    /// A fixed FMM setting (`fmm_order`, `fmm_theta`, `fmm_leaf_size`) instead of tolerance mode.
    pub fmm_fixed: Option<FmmParams>,
    /// Particle spacing (m).
    pub h: f64,
    /// Particle core size σ (m).
    pub sigma: f64,
    /// VTK frame interval in steps (0: none).
    pub output_every: usize,
    /// The rings of the scene (in the modelled sector).
    pub rings: Vec<Ring>,
    /// Image copies.
    pub images: Images,
    /// The number of rotational copies (1 without images).
    pub z: usize,
    /// Redistribution (None: never).
    pub remesh: Option<Remesh>,
    /// Particles beyond this axial coordinate (along the images' axis, or z) are deleted.
    pub delete_behind: f64,
    /// Divergence relaxation time τ (s), if on.
    pub relax: Option<f64>,
}

/// When and how the particles are redistributed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Remesh {
    /// Every so many steps.
    pub every: usize,
    /// Relative strength threshold of the kept nodes.
    pub threshold: f64,
    /// Axial coordinate where redistribution begins.
    pub start: f64,
    /// The lattice: a Cartesian one through the origin, or (with rotational images) the sector.
    pub lattice: LatticeKind,
}

/// The lattice of a redistribution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LatticeKind {
    /// Cartesian, spacing h, through the origin; `start` is along z.
    Cartesian(crate::vpm::Lattice),
    /// The propeller's sector lattice about the images' axis.
    Sector(crate::vpm::SectorLattice),
}

impl VpmCase {
    /// Reads and validates a case file.
    pub fn load(path: &Path) -> Result<Self, CaseError> {
        let text = std::fs::read_to_string(path).map_err(|source| CaseError::Unreadable {
            path: path.to_path_buf(),
            source,
        })?;
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("case").to_string();
        Self::parse(&text, path, &stem)
    }

    /// Validates the TOML `text` (`path` and `stem` name it in errors and outputs).
    pub fn parse(text: &str, path: &Path, stem: &str) -> Result<Self, CaseError> {
        let file: CaseFile = toml::from_str(text).map_err(|e| CaseError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let bad = |key: &str, value: String, hint: &'static str| value_error(path, key, value, hint);
        if file.method != "vpm" {
            return Err(CaseError::Method {
                path: path.to_path_buf(),
                available: "\"vpm\"",
                method: file.method,
            });
        }
        let name = case_name(path, file.name.as_deref(), stem)?;
        let v = file.vpm.ok_or_else(|| missing_table(path, "vpm"))?;
        let positive = |key: &str, x: f64, hint: &'static str| positive_key(path, key, x, hint);
        let dt = positive("vpm.dt_s", v.dt_s, "a time step > 0 in seconds")?;
        let h = positive("vpm.h_m", v.h_m, "a particle spacing > 0 in metres")?;
        let overlap = positive(
            "vpm.sigma_over_h",
            v.sigma_over_h,
            "a core overlap > 0, typically 1 to 2",
        )?;
        if !(v.viscosity_m2_s.is_finite() && v.viscosity_m2_s >= 0.0) {
            return Err(bad(
                "vpm.viscosity_m2_s",
                v.viscosity_m2_s.to_string(),
                "a kinematic viscosity ≥ 0 in m²/s",
            ));
        }
        if !(v.subgrid_cs.is_finite() && v.subgrid_cs >= 0.0) {
            return Err(bad(
                "vpm.subgrid_cs",
                v.subgrid_cs.to_string(),
                "a Smagorinsky constant ≥ 0 (typically 0.1 to 0.2; 0: no subgrid model)",
            ));
        }
        let fmm_tolerance = v.fmm_tolerance.unwrap_or(DEFAULT_TOLERANCE);
        if !(MIN_TOLERANCE..1.0).contains(&fmm_tolerance) {
            return Err(bad(
                "vpm.fmm_tolerance",
                fmm_tolerance.to_string(),
                "a relative error in [1e-12, 1), e.g. 1e-6 (in f64, with orders up to 20, the FMM's \
                 velocity gradient reaches about 1e-11 at best: a smaller tolerance cannot be met)",
            ));
        }
        let fmm_fixed = match (v.fmm_order, v.fmm_theta, v.fmm_leaf_size) {
            (None, None, None) => None,
            (None, theta, leaf) => {
                let key = if theta.is_some() {
                    "vpm.fmm_theta"
                } else {
                    "vpm.fmm_leaf_size"
                };
                let value = theta.map_or_else(|| leaf.unwrap_or(0).to_string(), |t| t.to_string());
                return Err(bad(key, value, "a fixed FMM setting needs vpm.fmm_order too"));
            }
            (Some(order), _, _) if v.fmm_tolerance.is_some() => {
                return Err(bad(
                    "vpm.fmm_order",
                    order.to_string(),
                    "give either vpm.fmm_tolerance (tolerance mode) or a fixed setting (vpm.fmm_order, \
                     vpm.fmm_theta, vpm.fmm_leaf_size), not both",
                ));
            }
            (Some(order), theta, leaf) => {
                let params = FmmParams {
                    order,
                    theta: theta.unwrap_or(0.5),
                    leaf_size: leaf.unwrap_or(64),
                    ..FmmParams::default()
                };
                if let Err(e) = params.validate() {
                    let (key, value) = match e {
                        ParamError::OrderTooHigh { .. } => ("vpm.fmm_order", order.to_string()),
                        ParamError::InvalidTheta { theta } => ("vpm.fmm_theta", theta.to_string()),
                        _ => ("vpm.fmm_leaf_size", params.leaf_size.to_string()),
                    };
                    return Err(bad(key, value, "order ≤ 20 (MAX_ORDER), θ in [0, 1), leaf size ≥ 1"));
                }
                Some(params)
            }
        };
        let scheme = match v.scheme.as_str() {
            "euler" => Scheme::Euler,
            "rk2" => Scheme::Rk2,
            "rk3" => Scheme::Rk3,
            other => {
                return Err(bad(
                    "vpm.scheme",
                    format!("\"{other}\""),
                    "one of \"euler\", \"rk2\", \"rk3\"",
                ));
            }
        };
        let stretching = match v.stretching.as_str() {
            "off" => Stretching::Off,
            "classic" => Stretching::Classic,
            "transpose" => Stretching::Transpose,
            "mixed" => Stretching::Mixed,
            other => {
                return Err(bad(
                    "vpm.stretching",
                    format!("\"{other}\""),
                    "one of \"off\", \"classic\", \"transpose\", \"mixed\"",
                ));
            }
        };
        let finite3 = |key: &str, a: [f64; 3]| {
            if a.iter().all(|c| c.is_finite()) {
                Ok(Vec3::from(a))
            } else {
                Err(bad(key, format!("{a:?}"), "three finite numbers"))
            }
        };
        let unit3 = |key: &str, a: [f64; 3]| {
            // `unit` scales by a power of two first: |v| of [1e200, 1e200, 0] overflows and that
            // of [1e-200, 1e-200, 0] underflows, while both are fine directions.
            vortex_fmm::geom::unit(finite3(key, a)?).ok_or_else(|| bad(key, format!("{a:?}"), "a non-zero direction"))
        };
        let sigma = overlap * h;
        if v.rings.is_empty() {
            return Err(bad("vpm.rings", "[]".into(), "at least one [[vpm.rings]] entry"));
        }
        let mut rings = Vec::new();
        let mut particles = 0.0;
        for (i, r) in v.rings.iter().enumerate() {
            let key = |k: &str| format!("vpm.rings[{i}].{k}");
            let radius = positive(&key("radius_m"), r.radius_m, "a ring radius > 0 in metres")?;
            let core = positive(&key("core_m"), r.core_m, "an effective core size > 0 in metres")?;
            if !(r.circulation_m2_s.abs() <= MAX_CIRCULATION_M2_S) {
                return Err(bad(
                    &key("circulation_m2_s"),
                    r.circulation_m2_s.to_string(),
                    "a finite circulation within ±1e140 m²/s (the engine's strengths are bounded)",
                ));
            }
            if core < sigma {
                return Err(bad(
                    &key("core_m"),
                    core.to_string(),
                    "at least the particle core σ = sigma_over_h · h_m (refine h_m or enlarge the core)",
                ));
            }
            let mut ring = Ring::with_effective_core(radius, r.circulation_m2_s, core, sigma, h);
            if ring.cutoff * ring.core >= radius || core >= radius {
                return Err(bad(
                    &key("core_m"),
                    core.to_string(),
                    "a core smaller than the ring radius, whose sampled cross-section (3 σ_c, σ_c² = \
                     core_m² − σ²) fits inside it",
                ));
            }
            ring.centre = finite3(&key("centre_m"), r.centre_m)?;
            ring.axis = unit3(&key("axis"), r.axis)?;
            particles += ring.particle_count();
            if particles > MAX_PARTICLES {
                return Err(bad(
                    &key("radius_m, core_m"),
                    format!("{radius} m, {core} m with h_m = {h} m: {particles:.3e} particles in all"),
                    "a scene of at most 3e7 particles (each ring has about (2πR/h)·π(3σ_c/h)²): \
                     a coarser h_m, a smaller ring or a thinner core",
                ));
            }
            rings.push(ring);
        }
        if !(v.remesh_threshold.is_finite() && (0.0..1.0).contains(&v.remesh_threshold)) {
            return Err(bad(
                "vpm.remesh_threshold",
                v.remesh_threshold.to_string(),
                "a fraction in [0, 1), e.g. 1e-4",
            ));
        }
        if v.remesh_start_m.is_nan() || v.delete_behind_m.is_nan() {
            return Err(bad(
                "vpm.remesh_start_m / delete_behind_m",
                "NaN".into(),
                "an axial coordinate in metres",
            ));
        }
        if v.delete_behind_m == f64::NEG_INFINITY {
            return Err(bad(
                "vpm.delete_behind_m",
                "-inf".into(),
                "an axial coordinate in metres beyond which particles are deleted (-inf would delete \
                 every particle; leave the key out to delete none)",
            ));
        }
        let relax = match v.relax_time_s {
            0.0 => None,
            tau if tau.is_finite() && tau >= dt && stretching != Stretching::Off => Some(tau),
            tau => {
                return Err(bad(
                    "vpm.relax_time_s",
                    tau.to_string(),
                    "0 (off) or a time ≥ dt_s, with stretching on (relaxation uses ∇u)",
                ));
            }
        };
        let mut sector_axis = None;
        let (images, z) = match &v.images {
            None => (Images::none(), 1),
            Some(im) => {
                let axis = unit3("vpm.images.axis", im.axis)?;
                let origin = finite3("vpm.images.origin_m", im.origin_m)?;
                sector_axis = Some((axis, origin));
                if im.rotational == 0
                    || im.rotational > MAX_ROTATIONAL
                    || im.rotational as f64 * particles > MAX_SOURCES
                {
                    return Err(bad(
                        "vpm.images.rotational",
                        im.rotational.to_string(),
                        "a number of copies Z from 1 to 1000, with Z × the scene's particles at most 3e8 \
                         (the FMM's sources)",
                    ));
                }
                let images = Images::rotational(im.rotational, axis, origin).map_err(|_| {
                    bad(
                        "vpm.images.rotational",
                        im.rotational.to_string(),
                        "a number of copies Z ≥ 1",
                    )
                })?;
                for (i, ring) in rings.iter().enumerate() {
                    let span = ring.angular_span(axis, origin);
                    if span >= std::f64::consts::TAU / im.rotational as f64 {
                        return Err(bad(
                            &format!("vpm.rings[{i}]"),
                            format!("{:.1}° about the images' axis", span.to_degrees()),
                            "a ring inside one sector of 360°/Z about vpm.images.axis (its copies \
                             would overlap it; place it off the axis, or lower Z)",
                        ));
                    }
                }
                (images, im.rotational)
            }
        };
        let remesh = (v.remesh_every > 0).then(|| {
            let lattice = match sector_axis {
                Some((axis, origin)) => {
                    let e1 = if axis.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
                    LatticeKind::Sector(
                        crate::vpm::SectorLattice::new(h, axis, origin, e1, z, v.remesh_start_m)
                            .expect("h, Z and the axis were validated"),
                    )
                }
                None => LatticeKind::Cartesian(crate::vpm::Lattice::new(h, Vec3::zeros()).expect("h > 0")),
            };
            Remesh {
                every: v.remesh_every,
                threshold: v.remesh_threshold,
                start: v.remesh_start_m,
                lattice,
            }
        });
        let freestream = finite3("vpm.freestream_m_s", v.freestream_m_s)?;
        // The engine takes coordinates within ±1e150 (f64 squares of distances): the rings and
        // the free stream's drift over the whole run must stay well inside, or the run would
        // stop at its first step outside.
        let reach = |r: &Ring| r.centre.amax() + r.radius;
        let scene = rings.iter().map(reach).fold(0.0, f64::max);
        if scene > MAX_REACH_M {
            return Err(bad(
                "vpm.rings.centre_m, radius_m",
                format!("{scene:e} m"),
                "rings within ±1e140 m of the origin (the engine's coordinates are bounded)",
            ));
        }
        let drift = freestream.amax() * dt * v.steps as f64;
        if scene + drift > MAX_REACH_M {
            return Err(bad(
                "vpm.freestream_m_s",
                format!("{:?}: {drift:e} m in {} steps of {dt} s", v.freestream_m_s, v.steps),
                "a free stream whose drift over the run keeps the particles within ±1e140 m",
            ));
        }
        Ok(VpmCase {
            name,
            steps: v.steps,
            dt,
            scheme,
            physics: Physics {
                freestream,
                stretching,
                viscosity: v.viscosity_m2_s,
                subgrid_cs: v.subgrid_cs,
                ..Physics::default()
            },
            fmm_tolerance,
            fmm_fixed,
            h,
            sigma,
            output_every: v.output_every,
            rings,
            images,
            z,
            remesh,
            delete_behind: v.delete_behind_m,
            relax,
        })
    }

    /// The FMM accuracy of the run: the fixed setting if given, the tolerance otherwise.
    pub fn accuracy(&self) -> Accuracy {
        self.fmm_fixed
            .map_or(Accuracy::Tolerance(self.fmm_tolerance), Accuracy::Fixed)
    }

    /// The axis along which `remesh_start_m` and `delete_behind_m` are measured, and its origin.
    pub fn axial_frame(&self) -> (Vec3, Vec3) {
        match self.remesh.map(|r| r.lattice) {
            Some(LatticeKind::Sector(s)) => (s.axis, s.origin),
            _ => (Vec3::z(), Vec3::zeros()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
method = "vpm"
[vpm]
steps = 3
dt_s = 0.01
h_m = 0.05
[[vpm.rings]]
radius_m = 1.0
circulation_m2_s = 1.0
core_m = 0.1
"#;

    fn parse(text: &str) -> Result<VpmCase, CaseError> {
        VpmCase::parse(text, Path::new("t.toml"), "t")
    }

    #[test]
    fn a_minimal_case_gets_its_defaults() {
        let c = parse(GOOD).unwrap();
        assert_eq!((c.name.as_str(), c.steps, c.z, c.scheme), ("t", 3, 1, Scheme::Rk3));
        assert!((c.sigma - 0.06).abs() < 1e-15 && (c.fmm_tolerance - 1e-6).abs() < 1e-20);
        assert_eq!(c.physics.stretching, Stretching::Classic);
        assert!(c.remesh.is_none() && c.delete_behind == f64::INFINITY);
        let sector = parse(&format!(
            "{}centre_m = [3.0, 0.0, 0.0]\n[vpm.images]\nrotational = 5\n",
            GOOD.replace("h_m = 0.05", "h_m = 0.05\nremesh_every = 4")
        ))
        .unwrap();
        assert!(matches!(sector.remesh.unwrap().lattice, LatticeKind::Sector(s) if s.z == 5));
    }

    /// The panel-method case files of the validation (DESIGN §6 names) stay valid.
    #[test]
    fn the_validation_bem_cases_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/cases");
        let plain = BemCase::load(&dir.join("pptc_bem_j1.0.toml")).unwrap();
        assert_eq!(
            (plain.name.as_str(), plain.n_half, plain.n_radial),
            ("pptc_bem_j1.0", 30, 25)
        );
        assert!(plain.hub.is_none() && plain.experiment.as_ref().is_some_and(|e| e.len() == 5));
        assert!((plain.open_water.j - 1.0).abs() < 1e-15 && plain.open_water.kutta == Kutta::Linear);
        let hub = BemCase::load(&dir.join("pptc_bem_hub_j1.0.toml")).unwrap();
        let h = hub.hub.unwrap();
        assert_eq!((h.nose.len(), h.circumferential), (22, 8));
        // The cap's base 25 mm ahead of the propeller plane, its tip 108.69 mm further.
        assert!((h.nose[0].0 + 0.025).abs() < 1e-12 && (h.nose[21].0 + 0.13369).abs() < 1e-9);
        let vpm = BemCase::load(&dir.join("ring_gaussian.toml")).unwrap_err().to_string();
        assert!(vpm.contains("available: \"bem\""), "{vpm}");
    }

    /// The friction key picks each model; the transition Reynolds number defaults to 5e5.
    #[test]
    fn friction_models_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("validation/cases");
        let data = dir.join("../data");
        let text = std::fs::read_to_string(dir.join("pptc_bem_j1.0.toml"))
            .unwrap()
            .replace("../data/", &format!("{}/", data.display()));
        let with = |friction: &str| {
            let path = std::env::temp_dir().join(format!("propwake-friction-{}.toml", std::process::id()));
            std::fs::write(&path, text.replace("friction = \"schlichting\"", friction)).unwrap();
            let case = BemCase::load(&path);
            std::fs::remove_file(&path).unwrap();
            case.map(|c| c.open_water.friction)
        };
        assert_eq!(with("friction = \"off\"").unwrap(), Friction::Off);
        assert_eq!(
            with("friction = \"transitional\"").unwrap(),
            Friction::Transitional { re_transition: 5e5 }
        );
        assert_eq!(
            with("friction = \"transitional\"\nfriction_transition_re = 3e5").unwrap(),
            Friction::Transitional { re_transition: 3e5 }
        );
        let err = with("friction = \"laminar\"").unwrap_err().to_string();
        assert!(err.contains("bem.friction") && err.contains("transitional"), "{err}");
    }

    /// Each class of bad input names its key.
    #[test]
    fn bad_cases_name_the_key() {
        let unknown = parse(&GOOD.replace("dt_s", "dt")).unwrap_err().to_string();
        assert!(
            unknown.contains("unknown field `dt`") && unknown.contains("dt_s"),
            "{unknown}"
        );
        let negative = parse(&GOOD.replace("dt_s = 0.01", "dt_s = -0.01"))
            .unwrap_err()
            .to_string();
        assert!(negative.contains("vpm.dt_s = -0.01"), "{negative}");
        let core = parse(&GOOD.replace("core_m = 0.1", "core_m = 0.01"))
            .unwrap_err()
            .to_string();
        assert!(core.contains("vpm.rings[0].core_m"), "{core}");
        let scheme = parse(&GOOD.replace("h_m = 0.05", "h_m = 0.05\nscheme = \"rk4\""))
            .unwrap_err()
            .to_string();
        assert!(scheme.contains("vpm.scheme"), "{scheme}");
        let method = parse(&GOOD.replace("\"vpm\"", "\"bem\"")).unwrap_err().to_string();
        assert!(method.contains("not available here"), "{method}");
        let missing = VpmCase::load(Path::new("/nonexistent/case.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            missing.contains("cannot read case file /nonexistent/case.toml"),
            "{missing}"
        );
        let images = parse(&format!("{GOOD}[vpm.images]\nrotational = 0\n"))
            .unwrap_err()
            .to_string();
        assert!(images.contains("vpm.images.rotational"), "{images}");
        let subgrid = parse(&GOOD.replace("h_m = 0.05", "h_m = 0.05\nsubgrid_cs = -0.1"))
            .unwrap_err()
            .to_string();
        assert!(subgrid.contains("vpm.subgrid_cs = -0.1"), "{subgrid}");
        let on = parse(&GOOD.replace("h_m = 0.05", "h_m = 0.05\nsubgrid_cs = 0.15")).unwrap();
        assert!((on.physics.subgrid_cs - 0.15).abs() < 1e-15);
    }

    fn error_of(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    /// Values a first check let through and a run then failed on (or ran wrongly with).
    #[test]
    fn non_physical_scenes_are_refused_by_name() {
        // A ring about the images' axis overlaps its own copies.
        let overlap = error_of(&format!("{GOOD}[vpm.images]\nrotational = 2\n"));
        assert!(
            overlap.contains("vpm.rings[0]") && overlap.contains("sector"),
            "{overlap}"
        );
        // Off the axis it fits in one of five sectors (72°; it spans about 51°).
        parse(&format!(
            "{GOOD}centre_m = [3.0, 0.0, 0.0]\n[vpm.images]\nrotational = 5\n"
        ))
        .unwrap();
        // The sampled core (3σ_c) wider than the radius gave negative volumes.
        let fat = error_of(
            &GOOD
                .replace("core_m = 0.1", "core_m = 0.5")
                .replace("radius_m = 1.0", "radius_m = 0.2"),
        );
        assert!(
            fat.contains("vpm.rings[0].core_m") && fat.contains("fits inside"),
            "{fat}"
        );
        // A typo in h_m: about 1.4e9 particles, refused before any is made.
        let huge = error_of(&GOOD.replace("h_m = 0.05", "h_m = 0.0005"));
        assert!(
            huge.contains("radius_m, core_m") && huge.contains("particles in all"),
            "{huge}"
        );
        let copies = error_of(&format!(
            "{GOOD}centre_m = [3.0, 0.0, 0.0]\n[vpm.images]\nrotational = 100000000000\n"
        ));
        assert!(copies.contains("vpm.images.rotational"), "{copies}");
        let tight = error_of(&GOOD.replace("h_m = 0.05", "h_m = 0.05\nfmm_tolerance = 1e-300"));
        assert!(tight.contains("vpm.fmm_tolerance"), "{tight}");
        parse(&GOOD.replace("h_m = 0.05", "h_m = 0.05\nfmm_tolerance = 1e-12")).unwrap();
        let gone = error_of(&GOOD.replace("h_m = 0.05", "h_m = 0.05\ndelete_behind_m = -inf"));
        assert!(gone.contains("vpm.delete_behind_m"), "{gone}");
        // A free stream of 1e300 m/s ran until the engine refused its first step's positions.
        let fast = error_of(&GOOD.replace("h_m = 0.05", "h_m = 0.05\nfreestream_m_s = [1e300, 0, 0]"));
        assert!(fast.contains("vpm.freestream_m_s") && fast.contains("drift"), "{fast}");
        parse(&GOOD.replace("h_m = 0.05", "h_m = 0.05\nfreestream_m_s = [-1e6, 0, 0]")).unwrap();
        let strong = error_of(&GOOD.replace("circulation_m2_s = 1.0", "circulation_m2_s = 1e300"));
        assert!(strong.contains("vpm.rings[0].circulation_m2_s"), "{strong}");
        let far = error_of(&format!("{GOOD}centre_m = [1e145, 0.0, 0.0]\n"));
        assert!(far.contains("vpm.rings.centre_m"), "{far}");
    }

    /// `[x, y, z]` keys take three numbers, no more (serde's arrays dropped the rest), and a
    /// direction of any scale is normalised (|v| of 1e200 components overflows, of 1e-200 underflows).
    #[test]
    fn vectors_take_exactly_three_numbers_of_any_scale() {
        let long = error_of(&format!("{GOOD}centre_m = [5.0, 0.0, 0.0, 9.0]\n"));
        assert!(
            long.contains("invalid length 4") && long.contains("three numbers"),
            "{long}"
        );
        let short = error_of(&format!("{GOOD}axis = [0.0, 1.0]\n"));
        assert!(short.contains("invalid length 2"), "{short}");
        for scale in [1e200, 1e-200] {
            let c = parse(&format!("{GOOD}axis = [{scale:e}, {scale:e}, 0.0]\n")).unwrap();
            let expected = Vec3::new(1.0, 1.0, 0.0).normalize();
            assert!(
                (c.rings[0].axis - expected).norm() < 1e-15,
                "{scale:e}: {:?}",
                c.rings[0].axis
            );
        }
    }

    /// The outputs stay inside the output folder: `name` is one plain folder name.
    #[test]
    fn the_case_name_is_one_folder_name() {
        for bad in ["/tmp/escape", "../escaped", "", ".", "a/b", ".hidden"] {
            let e = error_of(&format!("name = {bad:?}\n{GOOD}"));
            assert!(e.contains("name") && e.contains("one folder name"), "{bad}: {e}");
        }
        assert_eq!(
            parse(&format!("name = \"ring-1.5_b\"\n{GOOD}")).unwrap().name,
            "ring-1.5_b"
        );
    }
}
