//! # echelon-recorder
//!
//! Records every topic of an Echelon swarm into one MCAP file, and reads, plots, reports and
//! exports such recordings.
//!
//! - [`run_recorder`] (the `echelon-recorder` binary): subscribes to every
//!   `<swarm>/<vehicle>/<kind>` topic, the clock and the fault topic, discovering late
//!   joiners, and writes
//!   [MCAP](https://mcap.dev) with JSON messages and JSON Schemas (Foxglove opens it), the
//!   scenario as an attachment; lockstep flow control through an observer acknowledgement.
//!   A file that cannot be written (a full disk) stops the recording, not the recorder
//!   ([`RecordingStopped`]): it goes on acknowledging the clock, so the flight goes on.
//! - [`RecordingWriter`]: the file format, also fed from the single-process simulator
//!   ([`record_simulation`]). Beside Echelon's channels, every recording holds Foxglove's
//!   well-known schemas ([`foxglove`]: `/tf`, `/scene`, `/<vehicle>/reference_path`, `/log`),
//!   so that Foxglove's 3D and Log panels show the flight (`docs/foxglove-layout.json`).
//! - [`Recording::open`]: reads a recording back into the bus payload types, also from a file
//!   whose recorder was killed (up to its last complete chunk).
//! - [`plot()`]: the paper's figures (x-y paths, height, generator errors, tracking errors,
//!   velocities, distances; with faults, the formation errors of the recovery metrics) as PNG,
//!   with an embedded font, every fault marked on the time axis.
//! - [`report()`]: the summary table (with its faults section: [`echelon_core::recovery`]) and
//!   the paper's numbers beside ours.
//! - [`export_csv`]: one CSV per topic.
//!
//! Axis convention (as everywhere in Echelon): NED, x north, y east, z down; heights are -z.
//!
//! ```
//! use echelon_recorder::{Recording, record_simulation, report};
//! use echelon_core::scenario::Scenario;
//!
//! let scenario = Scenario::builtin("section-4").unwrap();
//! let path = std::env::temp_dir().join(format!("doc-lib-{}.mcap", std::process::id()));
//! record_simulation(&scenario, 2.0, "doc", &path)?;
//! let rec = Recording::open(&path)?;
//! assert_eq!(rec.clock.len(), 100);
//! assert_eq!(rec.scenario.as_ref().map(|s| s.name.as_str()), Some("section-4"));
//! let r = report(&rec)?;
//! assert!(r.to_string().contains("leader"));
//! # std::fs::remove_file(&path)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod codec;
pub mod error;
pub mod export;
pub mod foxglove;
pub mod foxglove_layout;
mod frames;
pub mod plot;
pub mod reader;
pub mod record;
pub mod report;
pub mod writer;

pub use error::RecordingError;
pub use export::export_csv;
pub use plot::plot;
pub use reader::{ChannelInfo, Recording, VehicleTrack};
pub use record::{
    RecorderConfig, RecorderEvent, RecorderStats, RecordingStopped, StopReason, run_recorder,
    run_recorder_with,
};
pub use report::{PairStat, PaperCheck, Report, report};
pub use writer::{RecordingInfo, RecordingWriter, WriteStats, record_simulation, seal_stopped};
