//! Every file the solver writes, each written atomically (a temporary file in the same folder, then
//! a rename), so that an interrupted run never leaves a half-written output.
//!
//! * [`vtk`]: particles and panels as legacy-VTK polydata for ParaView.
//! * [`plot`]: PNG plots (the open-water curve against the experiment).
//! * [`checkpoint`]: the state of a particle-method run, from which it resumes.
//! * [`write_atomic`]: the one way files are written.

pub mod checkpoint;
pub mod plot;
pub mod vtk;

use std::io::Write;
use std::path::Path;

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// The summary JSON (also written to `summary.json`).
    pub json: serde_json::Value,
    /// The output folder.
    pub dir: std::path::PathBuf,
}

/// Writes `bytes` to `path` atomically (`path.tmp`, fsync, rename); creates the parent folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}
