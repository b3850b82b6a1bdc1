//! Recovery metrics of faults: what each fault of a run did to the formation, computed from the
//! fault occurrences ([`FaultOccurrence`]) and the per-frame samples the summary is made of
//! ([`VehicleSample`]), the same way by the launcher (from the bus) and `echelon report` (from a
//! recording), so that the report gives the run's own numbers.
//!
//! One [`FaultRecovery`] per `Applied` occurrence, at frame `F`:
//!
//! - **Its end** (`ended_frame`): the frame of the same fault's first `Ended` or `Restarted`
//!   occurrence at or after `F` (same `index`, `action` and `target`); `None` when it has none
//!   (a kill without restart, or a run that stopped first).
//! - **Episode**: the frames from `F` (included) to the next frame `F' > F` at which another
//!   fault is applied (excluded), or to the end of the run. Faults applied at the same frame
//!   share their episode. Every metric below is taken over the episode's frames.
//! - **Dependents**: for a `<vehicle>/brain`, `<vehicle>/plant` or `<vehicle>` target, the
//!   vehicle itself and every vehicle that follows it, directly or down a cascade, in the
//!   scenario's leader graph; for `mocap` and `recorder`, every vehicle. In the scenario's order.
//! - **Reaction** of a dependent ([`Reaction`]): the first frame `≥ F` of the episode in which
//!   its brain state is `hold`, `failed` or `leading` ([`REACTION_STATES`]), as that state and
//!   its number of frames after `F`; `state: None` when it never reacted in the episode.
//! - **Formation error** of a follower `i` in a frame (the one [`RecoveryTracker`] uses for the
//!   next two items): the summary's true error ([`crate::summary`], eq. (7), (33)) against its
//!   scenario leader `j` while `j` is airborne, its brain not `failed`, and no direct follower of
//!   `j` has reported `leading` in the run so far (no hand-over); otherwise (after a hand-over,
//!   or a leader on the floor, failed or unseen) the brain's own `formation_error_m` from its
//!   status. The true error also gives way to the brain's when it cannot be computed (no
//!   virtual heading in the frame).
//! - **Counted followers** of a frame: the vehicles with a scenario leader that have a sample in
//!   the frame, are airborne, and whose brain is not `failed` (a follower without a sample, a
//!   brain that is dead or silent, is not counted).
//! - **In formation** (a frame of an episode): at least one follower is counted, every
//!   follower that was airborne at `F` is counted again (but the vehicle of a kill or term
//!   without a restart, which is not coming back: a follower landed by the fault and started
//!   again is back only once it has rejoined), and every counted follower
//!   is in state `formation` (or `leading`: a successor flying on in formation with its
//!   dead-reckoned leader after a hand-over, [`crate::handover`]) with its formation error at
//!   most the scenario's `formation.recovered_within_m` (default 0.1 m).
//! - **`frames_to_formation`**: the frames from the fault's end (`ended_frame`, or `F` when it
//!   has none) to the first frame `k` at or after it from which [`RECOVERED_FRAMES`] (50)
//!   consecutive frames of the episode are in formation; `None` when that never happens in the
//!   episode.
//! - **`worst_formation_error_m`**: the largest formation error of a counted follower in the
//!   episode.
//! - **`least_separation_m`**: the smallest distance between the true positions of two vehicles
//!   with at least one of them airborne, in the episode (as the summary's minimum separation).
//! - **`landed`**: the vehicles airborne at `F` (in frame `F`'s sample, or, without one, in
//!   their last sample before it) that were on the floor in some frame of the episode.
//!
//! Frames are the motion-capture frame numbers. Occurrences are keyed by their frame, not by
//! the order in which they are added: an occurrence may be added before or after frames that
//! precede its own (the launcher adds frame `F`'s before it adds frame `F - 1`), but must be
//! added before its own frame is. One added later counts from the next frame added.

use crate::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};
use crate::summary::VehicleSample;
use serde::{Deserialize, Serialize};

/// Consecutive frames in formation after which a fault's formation is back.
pub const RECOVERED_FRAMES: u64 = 50;

/// The brain states that are a dependent's reaction to a fault.
pub const REACTION_STATES: [&str; 3] = ["hold", "failed", "leading"];

/// The brain states of a counted follower that is in formation (module doc).
const FORMATION_STATES: [&str; 2] = ["formation", "leading"];

/// One dependent's reaction to a fault (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reaction {
    /// The dependent vehicle.
    pub vehicle: String,
    /// The first reaction state (`hold`, `failed` or `leading`), `None` when it never reacted
    /// in the episode.
    pub state: Option<String>,
    /// Frames from the fault's frame to that state's first frame.
    pub frames_after_fault: Option<u64>,
}

/// What one fault did to the formation (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecovery {
    /// One line: target, action, frame and time, span ([`describe_occurrence`]).
    pub fault: String,
    /// Its index in the scenario's `[[faults]]`; `None` for a live injection.
    pub index: Option<usize>,
    /// The action (`kill`, `freeze`, ...).
    pub action: String,
    /// The target (`f1/brain`, `mocap`, `f2`, ...).
    pub target: String,
    /// The frame at which it was applied, `F`.
    pub applied_frame: u64,
    /// Sim time of that frame, s.
    pub applied_time_s: f64,
    /// The frame of its `Ended` or `Restarted` occurrence.
    pub ended_frame: Option<u64>,
    /// Sim time of that frame, s.
    pub ended_time_s: Option<f64>,
    /// Frames summarised in its episode.
    pub episode_frames: u64,
    /// The formation error within which the formation counts as back, m
    /// (`formation.recovered_within_m`).
    pub recovered_within_m: f64,
    /// Each dependent's reaction, in the scenario's order.
    pub reactions: Vec<Reaction>,
    /// Frames from its end to the formation back (module doc).
    pub frames_to_formation: Option<u64>,
    /// Largest formation error of a counted follower in the episode, m.
    pub worst_formation_error_m: Option<f64>,
    /// Smallest distance between two vehicles (one airborne) in the episode, m.
    pub least_separation_m: Option<f64>,
    /// Vehicles airborne at `F` that were on the floor in some frame of the episode.
    pub landed: Vec<String>,
}

/// "f1/brain kill at frame 1500 (30.00 s), restarted after 100 frames": one line for tables and
/// figures (an `Applied` occurrence's span is its restart or its duration).
pub fn describe_occurrence(o: &FaultOccurrence) -> String {
    let mut s = format!(
        "{} {} at frame {} ({:.2} s)",
        o.target, o.action, o.frame, o.time_s
    );
    match o.action {
        ActionKind::Noise => s += &format!(", sigma {} m", o.value),
        ActionKind::Latency => s += &format!(", {} frames late", o.value),
        ActionKind::Flood => s += &format!(", {} commands per frame", o.value),
        _ => {}
    }
    if o.span_frames > 0 {
        if matches!(o.action, ActionKind::Kill | ActionKind::Term) {
            s += &format!(", restarted after {} frames", o.span_frames);
        } else {
            s += &format!(" for {} frames", o.span_frames);
        }
    }
    s
}

/// A fault's `Applied` occurrence and its end (`Ended` or `Restarted`), if any.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpan {
    /// The `Applied` occurrence.
    pub applied: FaultOccurrence,
    /// Its end ([`FaultRecovery::ended_frame`]).
    pub end: Option<FaultOccurrence>,
}

fn same_fault(a: &FaultOccurrence, b: &FaultOccurrence) -> bool {
    a.index == b.index && a.action == b.action && a.target == b.target
}

/// For each of `applied` (sorted by frame), the index in `ends` of its end: each end, in frame
/// order, ends the latest applied occurrence of the same fault (`index`, `action`, `target`) at
/// or before its frame that has no end yet.
fn pair_ends(applied: &[&FaultOccurrence], ends: &[&FaultOccurrence]) -> Vec<Option<usize>> {
    let mut order: Vec<usize> = (0..ends.len()).collect();
    order.sort_by_key(|&e| ends[e].frame);
    let mut paired = vec![None; applied.len()];
    for e in order {
        let end = ends[e];
        if let Some(a) = (0..applied.len()).rev().find(|&a| {
            paired[a].is_none() && applied[a].frame <= end.frame && same_fault(applied[a], end)
        }) {
            paired[a] = Some(e);
        }
    }
    paired
}

/// Every `Applied` occurrence of `occurrences` with its end, in frame order (module doc; the
/// figures mark these spans).
pub fn pair_occurrences(occurrences: &[FaultOccurrence]) -> Vec<FaultSpan> {
    let mut applied: Vec<&FaultOccurrence> = occurrences
        .iter()
        .filter(|o| o.phase == Phase::Applied)
        .collect();
    applied.sort_by_key(|o| o.frame);
    let ends: Vec<&FaultOccurrence> = occurrences
        .iter()
        .filter(|o| o.phase != Phase::Applied)
        .collect();
    pair_ends(&applied, &ends)
        .into_iter()
        .zip(&applied)
        .map(|(e, a)| FaultSpan {
            applied: (*a).clone(),
            end: e.map(|e| ends[e].clone()),
        })
        .collect()
}

/// One `Applied` occurrence's episode, accumulated frame by frame.
#[derive(Debug, Clone)]
struct Episode {
    applied: FaultOccurrence,
    /// Vehicle indices, in the scenario's order.
    dependents: Vec<usize>,
    frames: u64,
    /// Per dependent: the first reaction frame and state.
    reactions: Vec<Option<(u64, &'static str)>>,
    /// Per vehicle, set at the episode's first frame.
    airborne_at_start: Vec<bool>,
    landed: Vec<bool>,
    /// (frame, in formation) of every frame of the episode.
    in_formation: Vec<(u64, bool)>,
    worst: Option<f64>,
    least: Option<f64>,
}

fn min_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

fn max_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.max(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

/// Accumulates fault occurrences and frames into [`FaultRecovery`]s (module doc). The
/// [`crate::summary::SummaryBuilder`] holds one and feeds it every frame.
#[derive(Debug, Clone)]
pub struct RecoveryTracker {
    names: Vec<String>,
    /// Scenario leader of each vehicle.
    leaders: Vec<Option<usize>>,
    recovered_within_m: f64,
    /// Every occurrence added (an identical one added again is ignored).
    occurrences: Vec<FaultOccurrence>,
    /// One per `Applied` occurrence, sorted by frame (stable).
    episodes: Vec<Episode>,
    last_on_ground: Vec<Option<bool>>,
    /// Per vehicle: a direct follower of it reported `leading` (a hand-over).
    handed_over: Vec<bool>,
    last_errors: Vec<Option<f64>>,
}

impl RecoveryTracker {
    /// For vehicles `names`; `leaders[i]` is the index of `i`'s scenario leader; the formation
    /// is back within `recovered_within_m`, m.
    pub fn new(names: Vec<String>, leaders: Vec<Option<usize>>, recovered_within_m: f64) -> Self {
        let n = names.len();
        Self {
            names,
            leaders,
            recovered_within_m,
            occurrences: Vec::new(),
            episodes: Vec::new(),
            last_on_ground: vec![None; n],
            handed_over: vec![false; n],
            last_errors: vec![None; n],
        }
    }

    /// Sets the formation error within which the formation counts as back, m.
    pub fn set_recovered_within_m(&mut self, bound_m: f64) {
        self.recovered_within_m = bound_m;
    }

    /// The formation error within which the formation counts as back, m.
    pub fn recovered_within_m(&self) -> f64 {
        self.recovered_within_m
    }

    /// The formation error of each follower in the last frame, as this tracker uses it (module
    /// doc), m; `None` for leaders and followers without a sample.
    pub fn last_errors(&self) -> &[Option<f64>] {
        &self.last_errors
    }

    /// Vehicle `v` and every vehicle that follows it, directly or down a cascade, in order.
    fn followers_of(&self, v: usize) -> Vec<usize> {
        (0..self.names.len())
            .filter(|&i| {
                let mut cur = i;
                for _ in 0..=self.names.len() {
                    if cur == v {
                        return true;
                    }
                    match self.leaders.get(cur).copied().flatten() {
                        Some(l) => cur = l,
                        None => return false,
                    }
                }
                false
            })
            .collect()
    }

    fn dependents(&self, o: &FaultOccurrence) -> Vec<usize> {
        match o.target.vehicle() {
            None => (0..self.names.len()).collect(),
            Some(name) => match self.names.iter().position(|n| n == name) {
                Some(v) => self.followers_of(v),
                None => Vec::new(),
            },
        }
    }

    /// Adds one occurrence (module doc: keyed by its frame, added before its frame is).
    pub fn add_occurrence(&mut self, o: &FaultOccurrence) {
        if self.occurrences.contains(o) {
            return;
        }
        self.occurrences.push(o.clone());
        if o.phase != Phase::Applied {
            return;
        }
        let dependents = self.dependents(o);
        let n = self.names.len();
        let episode = Episode {
            applied: o.clone(),
            reactions: vec![None; dependents.len()],
            dependents,
            frames: 0,
            airborne_at_start: vec![false; n],
            landed: vec![false; n],
            in_formation: Vec::new(),
            worst: None,
            least: None,
        };
        let at = self
            .episodes
            .iter()
            .position(|e| e.applied.frame > o.frame)
            .unwrap_or(self.episodes.len());
        self.episodes.insert(at, episode);
    }

    /// Adds frame `frame`: `samples[i]` is vehicle `i`'s (`None` when not seen), `true_errors[i]`
    /// the summary's true formation error of follower `i` in it.
    pub fn add_frame(
        &mut self,
        frame: u64,
        samples: &[Option<VehicleSample>],
        true_errors: &[Option<f64>],
    ) {
        let n = self.names.len().min(samples.len());
        let sample = |i: usize| samples.get(i).copied().flatten();
        for i in 0..n {
            if let (Some(s), Some(j)) = (sample(i), self.leaders[i])
                && s.state == "leading"
            {
                self.handed_over[j] = true;
            }
        }
        // Each follower's error and whether the frame is in formation.
        let mut counted = 0usize;
        let mut counted_i: Vec<usize> = Vec::with_capacity(n);
        let mut in_formation = true;
        let mut worst: Option<f64> = None;
        for i in 0..self.names.len() {
            self.last_errors[i] = None;
            let (Some(j), Some(s)) = (self.leaders[i], sample(i)) else {
                continue;
            };
            let leader_flies = sample(j)
                .is_some_and(|l| !l.on_ground && l.state != "failed" && !self.handed_over[j]);
            let true_error = true_errors.get(i).copied().flatten();
            let e = if leader_flies {
                true_error.or(s.formation_error_m)
            } else {
                s.formation_error_m
            };
            self.last_errors[i] = e;
            if s.on_ground || s.state == "failed" {
                continue;
            }
            counted += 1;
            counted_i.push(i);
            worst = max_opt(worst, e);
            let within = e.is_some_and(|e| e <= self.recovered_within_m);
            in_formation &= within && FORMATION_STATES.contains(&s.state);
        }
        let in_formation = in_formation && counted > 0;
        let mut least: Option<f64> = None;
        for a in 0..n {
            for b in a + 1..n {
                if let (Some(x), Some(y)) = (sample(a), sample(b))
                    && !(x.on_ground && y.on_ground)
                {
                    least = min_opt(least, Some((x.position_m - y.position_m).norm()));
                }
            }
        }
        // The episodes of the newest fault applied at or before this frame.
        let current = self
            .episodes
            .iter()
            .filter(|e| e.applied.frame <= frame)
            .map(|e| e.applied.frame)
            .max();
        for e in &mut self.episodes {
            if Some(e.applied.frame) != current {
                continue;
            }
            if e.frames == 0 {
                for (i, airborne) in e.airborne_at_start.iter_mut().enumerate() {
                    *airborne = sample(i)
                        .map(|s| !s.on_ground)
                        .or(self.last_on_ground[i].map(|g| !g))
                        .unwrap_or(false);
                }
            }
            e.frames += 1;
            for (d, r) in e.dependents.iter().zip(&mut e.reactions) {
                if r.is_none()
                    && let Some(s) = sample(*d)
                    && let Some(state) = REACTION_STATES.iter().find(|x| **x == s.state)
                {
                    *r = Some((frame.saturating_sub(e.applied.frame), *state));
                }
            }
            for i in 0..n {
                if e.airborne_at_start[i] && sample(i).is_some_and(|s| s.on_ground) {
                    e.landed[i] = true;
                }
            }
            // The formation is back only with every follower that flew at F and is to come
            // back (all but the vehicle of a kill without a restart): a follower landed by the
            // fault and started again counts once more only when it has rejoined.
            let gone_for_good = match &e.applied.target {
                FaultTarget::Brain(v) | FaultTarget::Plant(v)
                    if e.applied.action.on_process()
                        && e.applied.action != ActionKind::Freeze
                        && e.applied.span_frames == 0 =>
                {
                    Some(v.as_str())
                }
                _ => None,
            };
            let all_back = (0..n).all(|i| {
                self.leaders[i].is_none()
                    || !e.airborne_at_start[i]
                    || gone_for_good == Some(self.names[i].as_str())
                    || counted_i.contains(&i)
            });
            e.in_formation.push((frame, in_formation && all_back));
            e.worst = max_opt(e.worst, worst);
            e.least = min_opt(e.least, least);
        }
        for i in 0..n {
            if let Some(s) = sample(i) {
                self.last_on_ground[i] = Some(s.on_ground);
            }
        }
    }

    /// The recovery of every fault applied so far, in frame order.
    pub fn finish(&self) -> Vec<FaultRecovery> {
        let applied: Vec<&FaultOccurrence> = self.episodes.iter().map(|e| &e.applied).collect();
        let ends: Vec<&FaultOccurrence> = self
            .occurrences
            .iter()
            .filter(|o| o.phase != Phase::Applied)
            .collect();
        let paired = pair_ends(&applied, &ends);
        self.episodes
            .iter()
            .zip(paired)
            .map(|(e, end)| {
                let end = end.map(|k| ends[k]);
                let from = end.map_or(e.applied.frame, |o| o.frame);
                FaultRecovery {
                    fault: describe_occurrence(&e.applied),
                    index: e.applied.index,
                    action: e.applied.action.to_string(),
                    target: e.applied.target.to_string(),
                    applied_frame: e.applied.frame,
                    applied_time_s: e.applied.time_s,
                    ended_frame: end.map(|o| o.frame),
                    ended_time_s: end.map(|o| o.time_s),
                    episode_frames: e.frames,
                    recovered_within_m: self.recovered_within_m,
                    reactions: e
                        .dependents
                        .iter()
                        .zip(&e.reactions)
                        .map(|(d, r)| Reaction {
                            vehicle: self.names[*d].clone(),
                            state: r.map(|(_, s)| s.to_string()),
                            frames_after_fault: r.map(|(k, _)| k),
                        })
                        .collect(),
                    frames_to_formation: back_after(&e.in_formation, from),
                    worst_formation_error_m: e.worst,
                    least_separation_m: e.least,
                    landed: (0..self.names.len())
                        .filter(|&i| e.landed[i])
                        .map(|i| self.names[i].clone())
                        .collect(),
                }
            })
            .collect()
    }
}

/// Frames from `from` to the first frame at or after it that starts [`RECOVERED_FRAMES`]
/// consecutive frames in formation.
fn back_after(frames: &[(u64, bool)], from: u64) -> Option<u64> {
    let mut run_start: Option<u64> = None;
    let mut run = 0u64;
    for &(k, ok) in frames.iter().filter(|(k, _)| *k >= from) {
        if ok {
            run_start.get_or_insert(k);
            run += 1;
            if run >= RECOVERED_FRAMES {
                return run_start.map(|s| s - from);
            }
        } else {
            run_start = None;
            run = 0;
        }
    }
    None
}

#[cfg(test)]
mod tests;
