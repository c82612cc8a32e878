//! Checkpoints of a particle-method run (DESIGN §5.5): the whole state after a step, in bincode,
//! written atomically, from which `propwake run CASE --resume` continues.
//!
//! The state is the particles (x, α, V, σ), the step and the time, and what the outputs need to
//! cover the whole run: the diagnostics rows so far, the step times, the warnings, the
//! redistributions and the right-hand side's time split. The integrators keep nothing between
//! steps (the low-storage registers start from zero each step), so with a fixed FMM setting a
//! resumed run computes the bits the uninterrupted run would have. Tolerance mode's choice is not
//! part of the state: a resumed run calibrates afresh on its first step, and agrees with the
//! uninterrupted one to the tolerance, as two separate runs of the same case do.
//!
//! A checkpoint resumes only the case that wrote it: it carries a fingerprint of the case
//! (everything but `steps`, `output_every` and `dt_s`, so that a finished run can be extended and a
//! run stopped by a blow-up resumed with a smaller step), and a file of another case or format
//! version is refused with a message saying why.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::case::VpmCase;
use crate::output::write_atomic;

/// The version of the checkpoint format; a file of another version is refused. Version 2 appends
/// a checksum of the encoded state; version 3 records the time steps used (`dt_segments`).
pub const FORMAT_VERSION: u32 = 3;

/// FNV-1a, 64 bits: the fingerprint's hash and the file's checksum (a damaged or edited file, not
/// an adversary, is what it guards against).
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The state of a particle-method run after `step` steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// [`FORMAT_VERSION`] when written.
    pub version: u32,
    /// [`fingerprint`] of the case that wrote it.
    pub fingerprint: u64,
    /// Steps completed.
    pub step: usize,
    /// Simulation time (s).
    pub t: f64,
    /// Core size σ (m).
    pub sigma: f64,
    /// Positions.
    pub x: Vec<[f64; 3]>,
    /// Vortex strengths.
    pub alpha: Vec<[f64; 3]>,
    /// Volumes.
    pub volume: Vec<f64>,
    /// `diagnostics.csv` so far (header and one row per step from step 0).
    pub csv: String,
    /// Wall time of each step so far (s).
    pub step_times: Vec<f64>,
    /// Warnings so far.
    pub warnings: Vec<String>,
    /// The redistributions so far, as the JSON array of `summary.json`'s `remeshes`.
    pub remeshes: String,
    /// The right-hand side's time split so far: FMM, pair sums, the rest (s).
    pub time_split_s: [f64; 3],
    /// Wall time of the run so far (s).
    pub elapsed_s: f64,
    /// The time steps so far: (first step, Δt in s) of each stretch run with one `dt_s` (a
    /// resumed run may change it).
    pub dt_segments: Vec<(usize, f64)>,
}

/// Why a checkpoint could not be written, read or resumed.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be written or read.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a checkpoint of this format.
    #[error("checkpoint {path} cannot be read ({message}); delete it and run without --resume")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// The file was written by another version of the format.
    #[error(
        "checkpoint {path} has format version {found}, this propwake writes version {FORMAT_VERSION}; \
         run without --resume"
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u32,
    },
    /// The file was written by another case (or the same case with other settings).
    #[error(
        "checkpoint {path} was written by another case or other settings of this one (only `steps`, \
         `output_every` and `dt_s` may change between a run and its resumption); run without --resume to \
         start afresh"
    )]
    OtherCase {
        /// The file.
        path: PathBuf,
    },
}

/// The file a run's checkpoint is written to, in its output folder.
pub fn path_in(dir: &Path) -> PathBuf {
    dir.join("checkpoint.bin")
}

/// A fingerprint of `case` without its `steps`, `output_every` and `dt` (FNV-1a of its debug form,
/// which prints every setting, the f64s to the last digit).
pub fn fingerprint(case: &VpmCase) -> u64 {
    let mut c = case.clone();
    c.steps = 0;
    c.output_every = 0;
    c.dt = 0.0;
    fnv1a(format!("{c:?}").bytes())
}

impl Checkpoint {
    /// Writes the checkpoint to `path` atomically.
    ///
    /// # Errors
    /// [`CheckpointError::Io`] when the file cannot be written.
    pub fn write(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut bytes = bincode::serde::encode_to_vec(self, bincode::config::standard())
            .map_err(|e| io(std::io::Error::other(e.to_string())))?;
        let checksum = fnv1a(bytes.iter().copied());
        bytes.extend_from_slice(&checksum.to_le_bytes());
        write_atomic(path, &bytes).map_err(io)
    }

    /// Reads the checkpoint at `path` and checks that it belongs to `case`.
    ///
    /// # Errors
    /// [`CheckpointError`]: an unreadable or corrupt file, another format version, another case.
    pub fn read_for(path: &Path, case: &VpmCase) -> Result<Self, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let corrupt = |message: String| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            message,
        };
        let sealed = bytes
            .split_last_chunk::<8>()
            .filter(|(state, checksum)| u64::from_le_bytes(**checksum) == fnv1a(state.iter().copied()));
        let Some((state, _)) = sealed else {
            // An older format has no checksum: its leading field, the version, gives the reason.
            let version: Result<(u32, usize), _> =
                bincode::serde::decode_from_slice(&bytes, bincode::config::standard());
            return Err(match version {
                Ok((found, _)) if found < FORMAT_VERSION => CheckpointError::Version {
                    path: path.to_path_buf(),
                    found,
                },
                _ => corrupt("its checksum does not match: the file was damaged, truncated or edited".into()),
            });
        };
        let (c, used): (Checkpoint, usize) = bincode::serde::decode_from_slice(state, bincode::config::standard())
            .map_err(|e| corrupt(e.to_string()))?;
        if used != state.len() {
            return Err(corrupt(format!("{} bytes after the checkpoint", state.len() - used)));
        }
        if c.version != FORMAT_VERSION {
            return Err(CheckpointError::Version {
                path: path.to_path_buf(),
                found: c.version,
            });
        }
        if c.fingerprint != fingerprint(case) {
            return Err(CheckpointError::OtherCase {
                path: path.to_path_buf(),
            });
        }
        let n = c.x.len();
        if c.alpha.len() != n || c.volume.len() != n || c.step_times.len() != c.step {
            return Err(corrupt("its arrays have inconsistent lengths".into()));
        }
        if c.sigma.to_bits() != case.sigma.to_bits() {
            return Err(corrupt(format!(
                "its particles' core size σ = {:e} m is not the case's {:e} m",
                c.sigma, case.sigma
            )));
        }
        Ok(c)
    }
}
