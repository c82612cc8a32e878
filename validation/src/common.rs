//! Helpers of the validation cases: check samples with their direct-sum reference, error norms on
//! the sample, atomic file writes, `.npy` output for the Python side, and the output folder.

use std::io::Write;
use std::path::{Path, PathBuf};

use vortex_fmm::testing::{SplitMix64, rel_l2_mat, rel_l2_vec};
use vortex_fmm::{Field, Kernel, Output, Par, Sources, Targets, Vec3, direct};

/// A random sample of target indices and the direct sum there.
pub struct Check {
    /// Sampled indices into the targets.
    pub index: Vec<usize>,
    /// Direct-sum field at the sampled targets.
    pub exact: Field,
}

impl Check {
    /// `m` targets drawn from `positions` (seeded), with the direct sum of `sources` there.
    pub fn new<K: Kernel>(
        kernel: &K,
        sources: &Sources<'_>,
        positions: &[Vec3],
        m: usize,
        seed: u64,
    ) -> Result<Self, String> {
        let mut rng = SplitMix64::new(seed);
        let m = m.min(positions.len());
        let index: Vec<usize> = if m == positions.len() {
            (0..m).collect()
        } else {
            (0..m)
                .map(|_| (rng.next_u64() % positions.len() as u64) as usize)
                .collect()
        };
        let probe: Vec<Vec3> = index.iter().map(|&i| positions[i]).collect();
        let exact = direct::evaluate(
            kernel,
            sources,
            Targets::Points(&probe),
            Output::VelocityGradient,
            Par::Rayon,
        )
        .map_err(|e| e.to_string())?;
        Ok(Self { index, exact })
    }

    /// Relative L2 errors (u, ∇u) of `field` on the sample.
    pub fn errors(&self, field: &Field) -> (f64, Option<f64>) {
        let u: Vec<Vec3> = self.index.iter().map(|&i| field.velocity[i]).collect();
        let eu = rel_l2_vec(&u, &self.exact.velocity);
        let eg = (!field.gradient.is_empty()).then(|| {
            let g: Vec<_> = self.index.iter().map(|&i| field.gradient[i]).collect();
            rel_l2_mat(&g, &self.exact.gradient)
        });
        (eu, eg)
    }
}

/// `out/validation/<case>/`, created.
pub fn out_dir(case: &str) -> Result<PathBuf, String> {
    let dir = Path::new("out").join("validation").join(case);
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    Ok(dir)
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let mut f = std::fs::File::create(&tmp).map_err(|e| format!("cannot write {}: {e}", tmp.display()))?;
    f.write_all(bytes)
        .map_err(|e| format!("cannot write {}: {e}", tmp.display()))?;
    f.sync_all()
        .map_err(|e| format!("cannot sync {}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("cannot rename to {}: {e}", path.display()))
}

/// A little-endian `.npy` (format 1.0) of `data` with `shape`; `dtype` is `<f8` or `<i8`.
fn npy(dtype: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_str = if shape.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '{dtype}', 'fortran_order': False, 'shape': {shape_str}, }}");
    // Magic (6) + version (2) + header length (2) + header + '\n' must be a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// Writes an (n, …) float64 array as `.npy`, atomically.
pub fn write_npy_f64(path: &Path, shape: &[usize], values: impl Iterator<Item = f64>) -> Result<(), String> {
    let data: Vec<u8> = values.flat_map(f64::to_le_bytes).collect();
    write_atomic(path, &npy("<f8", shape, &data))
}

/// Writes a 1-d int64 array as `.npy`, atomically.
pub fn write_npy_i64(path: &Path, values: &[i64]) -> Result<(), String> {
    let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    write_atomic(path, &npy("<i8", &[values.len()], &data))
}

/// Runs `validation/.venv/bin/python SCRIPT ARGS` after `setup_venv.sh`; returns stdout.
pub fn run_python(script: &str, args: &[String]) -> Result<String, String> {
    let setup = std::process::Command::new("bash")
        .arg("validation/fmm3d/setup_venv.sh")
        .status()
        .map_err(|e| format!("cannot run setup_venv.sh: {e}"))?;
    if !setup.success() {
        return Err("validation/fmm3d/setup_venv.sh failed (is the PyPI registry reachable?)".into());
    }
    let out = std::process::Command::new("validation/.venv/bin/python")
        .arg(script)
        .args(args)
        .stderr(std::process::Stdio::inherit())
        .output()
        .map_err(|e| format!("cannot run {script}: {e}"))?;
    if !out.status.success() {
        return Err(format!("{script} failed with {}", out.status));
    }
    String::from_utf8(out.stdout).map_err(|e| e.to_string())
}

/// The larger of the two errors (∇u absent counts as 0).
pub fn worst(e: (f64, Option<f64>)) -> f64 {
    e.0.max(e.1.unwrap_or(0.0))
}
