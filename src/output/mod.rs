//! Every file the solver writes, each written atomically (a temporary file in the same folder, then
//! a rename), so that an interrupted run never leaves a half-written output.
//!
//! * [`vtk`]: particles and panels as legacy-VTK polydata for ParaView.
//! * [`plot`]: PNG plots (the open-water curve against the experiment).
//! * [`checkpoint`]: the state of a particle-method run, from which it resumes.
//! * [`write_atomic`]: the one way files are written.
//! * [`Progress`]: what a run reports while it goes.

pub mod checkpoint;
pub mod plot;
pub mod vtk;

use std::io::Write;
use std::path::Path;

/// What a particle-method run reports as it goes, for a progress bar and the user's log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Progress<'a> {
    /// `done` of the run's `total` steps are finished (also on a resumed run's first report).
    Step {
        /// Steps finished.
        done: usize,
        /// The case's steps.
        total: usize,
    },
    /// A line for the user: a frame written, a warning, why the run stopped.
    Line(&'a str),
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// The summary JSON (also written to `summary.json`).
    pub json: serde_json::Value,
    /// The output folder.
    pub dir: std::path::PathBuf,
}

/// Writes `bytes` to `path` atomically (`path.tmp`, fsync, rename); creates the parent folder.
/// On failure the temporary file is removed, and `path` is as it was.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        // Best effort: the error to report is the write's, not the clean-up's.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A failed write leaves neither a `.tmp` file nor a changed target (here the target is a
    /// folder, so the rename fails after the temporary file was written).
    #[test]
    fn a_failed_write_leaves_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("propwake-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let target = dir.join("summary.json");
        std::fs::create_dir_all(&target).unwrap();
        assert!(write_atomic(&target, b"{}").is_err());
        assert!(target.is_dir() && !dir.join("summary.json.tmp").exists());
        write_atomic(&dir.join("ok.json"), b"{}").unwrap();
        assert_eq!(std::fs::read(dir.join("ok.json")).unwrap(), b"{}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
