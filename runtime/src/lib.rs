//! # echelon-runtime
//!
//! The process loops of an Echelon swarm, one per binary, over the library in `echelon-core`:
//! [`plant`] (an airframe), [`mocap`] (the emulated VICON and, in lockstep, the clock master),
//! [`brain`] (a leader or a follower; [`external_brain`] is a scenario's own brain command, such
//! as the Python follower), and [`launcher`] (`echelon run`, whose processes
//! [`supervisor`] starts, restarts and stops; [`campaign`] flies many runs of it), and
//! [`rogue`], the rogue publishers of the faults `flood` and `nan`; [`share`] is which part of a
//! scenario that spans hosts flies here. Each binary's `main`
//! parses its arguments with clap and calls `run` here; [`exit`] maps errors to exit codes in
//! one place. Every process's diagnostics on standard error go through [`say!`] (from the bus
//! crate, re-exported here), which never panics: a line that cannot be written (a full disk, a
//! closed pipe) is counted and reported once, and the process flies on.
//!
//! Clock modes (DESIGN.md): in **real time** the mocap ticks at its rate on the wall clock,
//! plants integrate continuously on the wall clock with the latest command held, and brains react
//! to each frame. In **lockstep** the mocap publishes frame `k` only when every live plant has
//! published its truth for `t_k`; each brain answers frame `k` with its command; each plant
//! integrates `[t_k, t_k+1]` on that command and publishes its truth for `k + 1`. A participant
//! that stops answering is dropped from the barrier after a wall-clock timeout.

// The flags' doc comments are their `--help` texts, which name placeholders such as
// `<swarm>/<vehicle>/truth` in angle brackets: they are help text, not HTML.
#![allow(rustdoc::invalid_html_tags)]

pub mod args;
pub mod barrier;
pub mod brain;
pub mod campaign;
pub mod exit;
pub mod external_brain;
pub mod fault_schedule;
pub mod foxglove;
pub mod handover;
pub mod inject;
pub mod launcher;
pub mod mocap;
pub mod output;
pub mod owners;
pub mod placement;
pub mod plant;
pub mod priority;
pub mod procfs;
pub mod rogue;
pub mod share;
pub mod signals;
pub mod supervisor;

pub use echelon_bus::{say, say_part};
