//! The report of a recording: the run summary table (the same numbers the launcher and the
//! single-process simulator compute, [`echelon_core::summary`]), the distances between
//! vehicles after settling, and, for the paper's scenarios, the paper's figures beside ours.
//!
//! Per frame `k`, each vehicle's [`VehicleSample`] is built as the launcher builds it from the
//! bus: from its status of frame `k` (brain state, formation started, the brain's own
//! formation error; without one the vehicle is not seen in that frame, a missed frame), its
//! truth of frame `k`, or else its newest before `k` (position, `Truth::ON_GROUND`), and its
//! reference of frame `k` (followers: virtual heading `heading_rad`; tracking error
//! `‖p - p_ref‖` once its virtual vehicle is initialised). Without a reference, its tracking
//! error is its status's `tracking_error_m` (its controller's `‖p̂ - p_d‖`).
//!
//! The fault events of the recording (`<swarm>/faults/fault`) are fed to the same builder
//! ([`SummaryBuilder::add_fault`]), so the summary's faults section
//! ([`echelon_core::recovery`]) is the run's own.

use std::fmt;

use echelon_core::summary::{RunSummary, SummaryBuilder, VehicleSample};
use echelon_messages::{BrainState, Truth};

use crate::error::RecordingError;
use crate::frames::{Frames, formation_pairs};
use crate::reader::Recording;

/// The distance between two vehicles after settling.
#[derive(Debug, Clone, PartialEq)]
pub struct PairStat {
    /// First vehicle (the leader for a leader-follower pair).
    pub a: String,
    /// Second vehicle.
    pub b: String,
    /// `leader-follower` or `followers` (same leader).
    pub relation: &'static str,
    /// The formation's designed distance, m: `‖d‖`, or `‖d_a - d_b‖` between followers.
    pub design_m: Option<f64>,
    /// Mean distance, m.
    pub mean_m: f64,
    /// Smallest distance, m.
    pub min_m: f64,
    /// Largest distance, m.
    pub max_m: f64,
    /// Largest `|distance - mean|`, m.
    pub max_dev_m: f64,
    /// Frames used.
    pub samples: usize,
}

/// One of the paper's numbers beside ours.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperCheck {
    /// What is compared.
    pub what: String,
    /// What the paper says.
    pub paper: String,
    /// What this recording gives.
    pub ours: String,
    /// Whether ours meets the paper's (None: not comparable).
    pub pass: Option<bool>,
}

/// The report of a recording (its `Display` is the text shown to people).
#[derive(Debug, Clone)]
pub struct Report {
    /// The file.
    pub path: String,
    /// The swarm.
    pub swarm: String,
    /// Messages read.
    pub messages: u64,
    /// Topics read.
    pub topics: usize,
    /// The file was finished (summary and index present).
    pub complete: bool,
    /// Where reading stopped on a truncated file.
    pub stopped_at: Option<String>,
    /// The summary table's numbers.
    pub summary: RunSummary,
    /// Distances from `window_start_s` on.
    pub pairs: Vec<PairStat>,
    /// Sim time from which errors and distances are summarised, s (trigger + settle).
    pub window_start_s: Option<f64>,
    /// The paper's figures beside ours (scenarios `section-3-3` and `section-4`).
    pub paper: Vec<PaperCheck>,
    /// Anything the reader should know (no scenario, ...).
    pub notes: Vec<String>,
}

/// A recording fed into a summary builder ([`summarise`]).
pub(crate) struct Summarised {
    /// The builder, every frame added.
    pub builder: SummaryBuilder,
    /// Its vehicles, in its order (the scenario's).
    pub names: Vec<String>,
    /// What the reader should know.
    pub notes: Vec<String>,
}

/// Feeds the frames and fault events of `rec` into a summary builder (module doc), calling
/// `on_frame(time_s, builder)` after each frame.
pub(crate) fn summarise(
    rec: &Recording,
    frames: &Frames,
    mut on_frame: impl FnMut(f64, &SummaryBuilder),
) -> Summarised {
    let mut notes = Vec::new();
    let mut builder = match &rec.scenario {
        Some(s) => SummaryBuilder::for_scenario(s),
        None => {
            notes.push(
                "no scenario in the recording: formation errors need the offsets, not computed"
                    .to_string(),
            );
            let b = SummaryBuilder::new(
                "(unknown)",
                frames.names.clone(),
                vec![None; frames.names.len()],
                0.0,
            );
            match rec.clock.first() {
                Some(t) if t.dt_s > 0.0 => b.with_frame_rate_hz(1.0 / t.dt_s),
                _ => b,
            }
        }
    };
    for o in rec.fault_occurrences() {
        builder.add_fault(&o);
    }
    let bad = rec.undecodable_faults();
    if bad > 0 {
        notes.push(format!(
            "{bad} fault events with codes that name no action, target or phase: left out"
        ));
    }
    // The builder's vehicle order (the scenario's), mapped to our aligned vehicles.
    let builder_names: Vec<String> = match &rec.scenario {
        Some(s) => s.vehicles.iter().map(|v| v.name.clone()).collect(),
        None => frames.names.clone(),
    };
    let map: Vec<Option<usize>> = builder_names.iter().map(|n| frames.index(n)).collect();
    let mut samples: Vec<Option<VehicleSample>> = vec![None; builder_names.len()];
    for (&k, &t) in &frames.times {
        for (slot, idx) in samples.iter_mut().zip(&map) {
            *slot = idx.and_then(|i| {
                let v = &frames.vehicles[i];
                let status = v.status.get(&k)?;
                let truth = v
                    .truth
                    .get(&k)
                    .or_else(|| v.truth.range(..k).next_back().map(|(_, t)| t))?;
                let reference = v.raw_reference.get(&k);
                Some(VehicleSample {
                    position_m: truth.position(),
                    on_ground: truth.has(Truth::ON_GROUND),
                    virtual_heading_rad: reference
                        .filter(|_| status.is_follower())
                        .map(|r| r.heading_rad),
                    tracking_error_m: v.tracking_error(k).or(Some(status.tracking_error_m)),
                    formation_started: status.formation_has_started(),
                    state: status.brain_state().unwrap_or(BrainState::Failed).as_str(),
                    formation_error_m: Some(status.formation_error_m),
                })
            });
        }
        builder.add_frame(t, &samples);
        on_frame(t, &builder);
    }
    Summarised {
        builder,
        names: builder_names,
        notes,
    }
}

/// Builds the report of `rec` (see the module doc).
pub fn report(rec: &Recording) -> Result<Report, RecordingError> {
    let frames = Frames::new(rec);
    if frames.names.is_empty() {
        return Err(RecordingError::Empty(format!(
            "{}: no vehicle topics in the recording",
            rec.path.display()
        )));
    }
    let Summarised {
        builder, mut notes, ..
    } = summarise(rec, &frames, |_, _| {});
    let summary = builder.finish();
    let window_start_s = summary.trigger_time_s.map(|t| t + summary.settle_s);
    if summary.trigger_time_s.is_none() {
        notes.push("the formation never started (no trigger): no distances after settling".into());
    }

    let mut pairs = Vec::new();
    if let Some(t0) = window_start_s {
        for (a, b, relation, design_m) in formation_pairs(rec, &frames) {
            let d: Vec<f64> = frames
                .distance_series(a, b)
                .into_iter()
                .filter(|(t, _)| *t >= t0)
                .map(|(_, d)| d)
                .collect();
            if d.is_empty() {
                continue;
            }
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let min = d.iter().copied().fold(f64::INFINITY, f64::min);
            let max = d.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            pairs.push(PairStat {
                a: frames.names[a].clone(),
                b: frames.names[b].clone(),
                relation,
                design_m,
                mean_m: mean,
                min_m: min,
                max_m: max,
                max_dev_m: (max - mean).max(mean - min),
                samples: d.len(),
            });
        }
    }

    let paper = paper_checks(&summary.scenario, &pairs);
    Ok(Report {
        path: rec.path.display().to_string(),
        swarm: rec.swarm.clone().unwrap_or_default(),
        messages: rec.message_count(),
        topics: rec.channels.len(),
        complete: rec.complete,
        stopped_at: rec.stopped_at.clone(),
        summary,
        pairs,
        window_start_s,
        paper,
        notes,
    })
}

fn worst<'a>(pairs: &'a [PairStat], relation: &str) -> Option<&'a PairStat> {
    pairs
        .iter()
        .filter(|p| p.relation == relation)
        .max_by(|x, y| x.max_dev_m.total_cmp(&y.max_dev_m))
}

fn paper_checks(scenario: &str, pairs: &[PairStat]) -> Vec<PaperCheck> {
    let mut out = Vec::new();
    let fmt_pair = |p: &PairStat| {
        format!(
            "{:.3} m ({}-{}, mean {:.3} m, {:.0}% of it)",
            p.max_dev_m,
            p.a,
            p.b,
            p.mean_m,
            100.0 * p.max_dev_m / p.mean_m.max(1e-9)
        )
    };
    match scenario {
        "section-3-3" => {
            for (relation, limit, label) in [
                (
                    "leader-follower",
                    0.1,
                    "leader-follower distance: deviation from its mean",
                ),
                (
                    "followers",
                    0.15,
                    "follower-follower distance: deviation from its mean",
                ),
            ] {
                let w = worst(pairs, relation);
                out.push(PaperCheck {
                    what: label.to_string(),
                    paper: format!(
                        "varies not more than {limit} m (Fig. 10; about 20% of the mean)"
                    ),
                    ours: w.map_or_else(|| "no data".to_string(), fmt_pair),
                    pass: w.map(|p| p.max_dev_m <= limit),
                });
            }
        }
        "section-4" => {
            for p in pairs.iter().filter(|p| p.relation == "followers") {
                out.push(PaperCheck {
                    what: format!("distance between followers {}-{}", p.a, p.b),
                    paper: "converges to |d_y1 - d_y2| = 0.35 + 0.35 = 0.7 m (Section 2.4)".into(),
                    ours: format!(
                        "mean {:.3} m, range {:.3}-{:.3} m (pass: mean within 0.05 m of 0.7)",
                        p.mean_m, p.min_m, p.max_m
                    ),
                    pass: Some((p.mean_m - 0.7).abs() <= 0.05),
                });
            }
            for p in pairs.iter().filter(|p| p.relation == "leader-follower") {
                out.push(PaperCheck {
                    what: format!("distance leader-follower {}-{}", p.a, p.b),
                    paper:
                        "|d| = |[0.35, ±0.35, -0.3]| = 0.58 m (formation design; no figure given)"
                            .into(),
                    ours: format!("mean {:.3} m, max deviation {:.3} m", p.mean_m, p.max_dev_m),
                    pass: None,
                });
            }
        }
        _ => {}
    }
    out
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Recording {} (swarm {}, scenario {}): {} messages on {} topics, {}",
            self.path,
            if self.swarm.is_empty() {
                "?"
            } else {
                &self.swarm
            },
            self.summary.scenario,
            self.messages,
            self.topics,
            if self.complete {
                "complete".to_string()
            } else {
                format!(
                    "truncated (read up to the last complete chunk: {})",
                    self.stopped_at.as_deref().unwrap_or("no summary")
                )
            }
        )?;
        writeln!(f)?;
        write!(f, "{}", self.summary.table())?;
        if !self.pairs.is_empty() {
            writeln!(f)?;
            writeln!(
                f,
                "Distances from t = {:.2} s (trigger + settle), true positions:",
                self.window_start_s.unwrap_or(0.0)
            )?;
            writeln!(
                f,
                "{:<18} {:<16} {:>9} {:>9} {:>9} {:>9} {:>13} {:>8}",
                "pair", "relation", "design", "mean", "min", "max", "max|d-mean|", "frames"
            )?;
            writeln!(
                f,
                "{:<18} {:<16} {:>9} {:>9} {:>9} {:>9} {:>13} {:>8}",
                "", "", "[m]", "[m]", "[m]", "[m]", "[m]", ""
            )?;
            for p in &self.pairs {
                writeln!(
                    f,
                    "{:<18} {:<16} {:>9} {:>9.3} {:>9.3} {:>9.3} {:>13.3} {:>8}",
                    format!("{}-{}", p.a, p.b),
                    p.relation,
                    p.design_m
                        .map_or_else(|| "-".to_string(), |d| format!("{d:.3}")),
                    p.mean_m,
                    p.min_m,
                    p.max_m,
                    p.max_dev_m,
                    p.samples
                )?;
            }
        }
        if !self.paper.is_empty() {
            writeln!(f)?;
            writeln!(f, "The paper beside this run:")?;
            for c in &self.paper {
                let verdict = match c.pass {
                    Some(true) => "ok",
                    Some(false) => "NOT MET",
                    None => "info",
                };
                writeln!(f, "- {} [{}]", c.what, verdict)?;
                writeln!(f, "    paper: {}", c.paper)?;
                writeln!(f, "    ours:  {}", c.ours)?;
            }
        }
        for n in &self.notes {
            writeln!(f, "note: {n}")?;
        }
        Ok(())
    }
}
