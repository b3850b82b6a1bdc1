//! CSV export: one file per topic, a header row of field names with units, one row per
//! message, for MATLAB (`readtable`) and pandas (`read_csv`).
//!
//! Files are named `<vehicle>.<kind>.csv` (the clock: `mocap.frame.csv`; the fault topic, when
//! the recording has fault events: `faults.csv`). Vector fields are
//! split into components: `position_ned_m_x [m]`, ..., quaternions `attitude_wxyz_w`, ....
//! Numbers are printed in Rust's shortest round-trip form.

use std::io::Write;
use std::path::{Path, PathBuf};

use echelon_bus::{CLOCK_SOURCE, TopicKind};

use crate::codec::Payload;
use crate::error::RecordingError;
use crate::reader::Recording;

fn write_csv<T: Payload>(path: &Path, rows: &[T]) -> Result<(), RecordingError> {
    let io = |source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut out = std::io::BufWriter::new(file);
    writeln!(out, "{}", T::csv_header().join(",")).map_err(io)?;
    let mut cells = Vec::new();
    for row in rows {
        cells.clear();
        row.csv_row(&mut cells);
        writeln!(out, "{}", cells.join(",")).map_err(io)?;
    }
    out.flush().map_err(io)
}

/// Writes one CSV per non-empty topic of `rec` into `dir` (created if needed); returns the
/// files written.
pub fn export_csv(rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, RecordingError> {
    std::fs::create_dir_all(dir).map_err(|source| RecordingError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    let name = |vehicle: &str, kind: TopicKind| dir.join(format!("{vehicle}.{kind}.csv"));
    if !rec.clock.is_empty() {
        let p = name(CLOCK_SOURCE, TopicKind::Frame);
        write_csv(&p, &rec.clock)?;
        written.push(p);
    }
    if !rec.faults.is_empty() {
        let p = dir.join("faults.csv");
        write_csv(&p, &rec.faults)?;
        written.push(p);
    }
    for (vehicle, t) in &rec.vehicles {
        macro_rules! one {
            ($field:ident, $kind:expr) => {
                if !t.$field.is_empty() {
                    let p = name(vehicle, $kind);
                    write_csv(&p, &t.$field)?;
                    written.push(p);
                }
            };
        }
        one!(truth, TopicKind::Truth);
        one!(pose, TopicKind::Pose);
        one!(cmd, TopicKind::Cmd);
        one!(reference, TopicKind::Reference);
        one!(status, TopicKind::Status);
    }
    Ok(written)
}
