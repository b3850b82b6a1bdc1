//! The numbers a run is judged by, computed incrementally from per-frame samples, the same way by
//! the single-process simulator, the launcher (from the bus) and `echelon report` (from a
//! recording).
//!
//! - **Formation error** of a follower `i` with leader `j` and offset `d`: the true positions
//!   expressed as the generator sees them, `e = R(ψ_vi)ᵀ (p_j - p_i)_xy - d_xy` and
//!   `e_z = p_jz - p_iz - d_z` (7), (33), with `ψ_vi` the heading of `i`'s virtual vehicle, and
//!   the error is `‖(e, e_z)‖`. Summarised (RMS and max) from `settle_s` after the trigger (35).
//! - **Tracking error**: `‖p - p_d‖` as the vehicle's controller computes it (43), RMS over the
//!   same window.
//! - **Minimum separation**: the smallest distance between any two vehicles' true positions while
//!   at least one of them is in the air, over the whole run.
//! - **Siblings**: for two followers of the same leader with the same `d_x`, Section 2.4 predicts
//!   a rigid formation at distance `|d_y1 - d_y2|` (horizontal); the mean and the largest
//!   deviation from the mean of their horizontal distance after settling.
//! - **Faults**: for every fault occurrence added ([`SummaryBuilder::add_fault`]), the
//!   recovery metrics of [`crate::recovery`] (reactions, frames until the formation is back,
//!   worst formation error, least separation, landings), one [`FaultRecovery`] per applied
//!   fault. Frames are numbered by their time (`round(t f)` at the motion capture's rate `f`,
//!   [`SummaryBuilder::with_frame_rate_hz`]; without a rate, by the order they are added from 0).

use crate::faults::FaultOccurrence;
use crate::generator::FormationOffset;
use crate::recovery::{FaultRecovery, RecoveryTracker};
use crate::virtual_vehicle::rotation;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// One vehicle in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleSample {
    /// True position, NED, m.
    pub position_m: Vector3<f64>,
    /// On the floor.
    pub on_ground: bool,
    /// Heading of its virtual vehicle (followers), rad.
    pub virtual_heading_rad: Option<f64>,
    /// `‖p - p_d‖`, m, when its controller ran.
    pub tracking_error_m: Option<f64>,
    /// Its status says its formation started.
    pub formation_started: bool,
    /// Lower-case brain state.
    pub state: &'static str,
    /// `formation_error_m` of its status: the brain's own `‖(e₁, e_z)‖`, m (followers; the
    /// recovery metrics use it after a hand-over, [`crate::recovery`]).
    pub formation_error_m: Option<f64>,
}

/// The summary of one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleSummary {
    /// The vehicle's name in the scenario.
    pub name: String,
    /// "leader" or "follower".
    pub role: String,
    /// Name of the vehicle it follows (followers); `None` for a leader.
    pub leader: Option<String>,
    /// RMS of the formation error after settling, m (followers).
    pub formation_rms_m: Option<f64>,
    /// Max of the formation error after settling, m (followers).
    pub formation_max_m: Option<f64>,
    /// RMS of the tracking error after settling, m.
    pub tracking_rms_m: Option<f64>,
    /// Smallest distance to any other vehicle, m.
    pub min_separation_m: Option<f64>,
    /// Frames in which the vehicle's sample was missing (no pose or no status).
    pub frames_missed: u64,
    /// Brain state in the last frame.
    pub final_state: String,
}

/// Two followers of the same leader (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiblingSummary {
    /// Name of the first follower of the pair (the earlier one in the scenario's order).
    pub a: String,
    /// Name of the second follower of the pair.
    pub b: String,
    /// `|d_y,a - d_y,b|`, m: the distance Section 2.4 predicts when `d_x,a = d_x,b`.
    pub predicted_m: f64,
    /// Mean horizontal distance after settling, m.
    pub mean_m: Option<f64>,
    /// Largest deviation from the mean, m.
    pub max_deviation_m: Option<f64>,
}

/// The summary of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Name of the scenario that was run.
    pub scenario: String,
    /// Number of frames summarised (frames added, whether or not every vehicle was seen).
    pub frames: u64,
    /// Sim time of the last frame, s.
    pub duration_s: f64,
    /// Sim time at which the trigger (35) fired.
    pub trigger_time_s: Option<f64>,
    /// Errors are summarised from `trigger_time_s + settle_s`.
    pub settle_s: f64,
    /// Smallest distance between any two vehicles, m.
    pub min_separation_m: Option<f64>,
    /// Worst formation RMS over the followers, m.
    pub worst_formation_rms_m: Option<f64>,
    /// One summary per vehicle, in the scenario's vehicle order.
    pub vehicles: Vec<VehicleSummary>,
    /// Pairs of followers of the same leader with equal `d_x`.
    pub siblings: Vec<SiblingSummary>,
    /// What each applied fault did ([`crate::recovery`]), in frame order; absent from the JSON
    /// of a run without faults.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultRecovery>,
}

#[derive(Debug, Clone, Default)]
struct Acc {
    formation_sq: f64,
    formation_max: f64,
    formation_n: u64,
    tracking_sq: f64,
    tracking_n: u64,
    min_sep: f64,
    missed: u64,
    state: &'static str,
}

/// Accumulates frames into a [`RunSummary`].
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    scenario: String,
    names: Vec<String>,
    leaders: Vec<Option<(usize, FormationOffset)>>,
    settle_s: f64,
    trigger_time_s: Option<f64>,
    frames: u64,
    last_time_s: f64,
    acc: Vec<Acc>,
    last_formation: Vec<Option<f64>>,
    /// (a, b, predicted distance, samples of the distance after settling).
    siblings: Vec<(usize, usize, f64, Vec<f64>)>,
    /// The motion capture's rate, Hz: frame numbers from times.
    frame_rate_hz: Option<f64>,
    recovery: RecoveryTracker,
}

impl SummaryBuilder {
    /// For vehicles `names`; `leaders[i]` is the index of `i`'s leader and its offset.
    pub fn new(
        scenario: &str,
        names: Vec<String>,
        leaders: Vec<Option<(usize, FormationOffset)>>,
        settle_s: f64,
    ) -> Self {
        let n = names.len();
        let mut siblings = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                if let (Some((la, da)), Some((lb, db))) = (leaders[a], leaders[b])
                    && la == lb
                    && da.dx_m == db.dx_m
                {
                    siblings.push((a, b, (da.dy_m - db.dy_m).abs(), Vec::new()));
                }
            }
        }
        let recovery = RecoveryTracker::new(
            names.clone(),
            leaders.iter().map(|l| l.map(|(j, _)| j)).collect(),
            crate::scenario::FormationConfig::default().recovered_within_m,
        );
        Self {
            siblings,
            frame_rate_hz: None,
            recovery,
            scenario: scenario.to_string(),
            names,
            leaders,
            settle_s,
            trigger_time_s: None,
            frames: 0,
            last_time_s: 0.0,
            acc: vec![
                Acc {
                    min_sep: f64::INFINITY,
                    state: "waiting",
                    ..Default::default()
                };
                n
            ],
            last_formation: vec![None; n],
        }
    }

    /// For the vehicles of a scenario, in its order.
    pub fn for_scenario(s: &crate::scenario::Scenario) -> Self {
        let names: Vec<String> = s.vehicles.iter().map(|v| v.name.clone()).collect();
        let leaders = s
            .vehicles
            .iter()
            .map(|v| {
                let l = v.leader.as_ref()?;
                let j = names.iter().position(|n| n == l)?;
                Some((j, FormationOffset::from(v.offset_m?)))
            })
            .collect();
        Self::new(&s.name, names, leaders, s.formation.settle_s)
            .with_frame_rate_hz(s.mocap.rate_hz)
            .with_recovered_within_m(s.formation.recovered_within_m)
    }

    /// Numbers frames by their time at a motion capture of `rate_hz`: frame `round(t rate_hz)`
    /// (the frames fault occurrences name).
    pub fn with_frame_rate_hz(mut self, rate_hz: f64) -> Self {
        self.frame_rate_hz = (rate_hz.is_finite() && rate_hz > 0.0).then_some(rate_hz);
        self
    }

    /// The formation error within which a fault's formation counts as back, m
    /// (`formation.recovered_within_m`; default 0.1).
    pub fn with_recovered_within_m(mut self, bound_m: f64) -> Self {
        self.recovery.set_recovered_within_m(bound_m);
        self
    }

    /// Adds a fault occurrence (applied, ended or restarted), as published on the fault topic.
    /// Occurrences are keyed by their frame, not by the order of the calls: add one before
    /// its own frame ([`crate::recovery`]).
    pub fn add_fault(&mut self, occurrence: &FaultOccurrence) {
        self.recovery.add_occurrence(occurrence);
    }

    /// The formation error of each follower in the last frame as the recovery metrics use it
    /// (the true one, or the brain's own after a hand-over: [`crate::recovery`]), m.
    pub fn last_recovery_errors(&self) -> &[Option<f64>] {
        self.recovery.last_errors()
    }

    /// The formation error within which a fault's formation counts as back, m.
    pub fn recovered_within_m(&self) -> f64 {
        self.recovery.recovered_within_m()
    }

    /// The formation error of each vehicle in the last frame (followers), m.
    pub fn last_formation_errors(&self) -> &[Option<f64>] {
        &self.last_formation
    }

    /// The trigger time, once known.
    pub fn trigger_time_s(&self) -> Option<f64> {
        self.trigger_time_s
    }

    /// Adds one frame; `samples[i]` is `None` when vehicle `i` was not seen.
    pub fn add_frame(&mut self, time_s: f64, samples: &[Option<VehicleSample>]) {
        let frame = match self.frame_rate_hz {
            Some(r) => (time_s * r).round().max(0.0) as u64,
            None => self.frames,
        };
        self.frames += 1;
        self.last_time_s = time_s;
        if self.trigger_time_s.is_none() && samples.iter().flatten().any(|s| s.formation_started) {
            self.trigger_time_s = Some(time_s);
        }
        let settled = self
            .trigger_time_s
            .is_some_and(|t0| time_s >= t0 + self.settle_s);
        for i in 0..self.names.len().min(samples.len()) {
            let Some(s) = samples[i] else {
                self.acc[i].missed += 1;
                self.last_formation[i] = None;
                continue;
            };
            self.acc[i].state = s.state;
            for (j, o) in samples.iter().enumerate().skip(i + 1) {
                if let Some(o) = o
                    && !(s.on_ground && o.on_ground)
                {
                    let d = (s.position_m - o.position_m).norm();
                    self.acc[i].min_sep = self.acc[i].min_sep.min(d);
                    self.acc[j].min_sep = self.acc[j].min_sep.min(d);
                }
            }
            self.last_formation[i] = None;
            if let (Some((j, d)), Some(h)) = (self.leaders[i], s.virtual_heading_rad)
                && let Some(Some(l)) = samples.get(j)
            {
                let rel =
                    rotation(h).transpose() * (l.position_m - s.position_m).xy() - d.horizontal();
                let ez = l.position_m.z - s.position_m.z - d.dz_m;
                let e = (rel.norm_squared() + ez * ez).sqrt();
                self.last_formation[i] = Some(e);
                if settled {
                    let a = &mut self.acc[i];
                    a.formation_sq += e * e;
                    a.formation_max = a.formation_max.max(e);
                    a.formation_n += 1;
                }
            }
            if settled && let Some(t) = s.tracking_error_m {
                let a = &mut self.acc[i];
                a.tracking_sq += t * t;
                a.tracking_n += 1;
            }
        }
        if settled {
            for (a, b, _, xs) in &mut self.siblings {
                if let (Some(Some(x)), Some(Some(y))) = (samples.get(*a), samples.get(*b)) {
                    xs.push((x.position_m - y.position_m).xy().norm());
                }
            }
        }
        self.recovery
            .add_frame(frame, samples, &self.last_formation);
    }

    /// The summary so far.
    pub fn finish(&self) -> RunSummary {
        let vehicles: Vec<VehicleSummary> = self
            .names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let a = &self.acc[i];
                let rms = |sq: f64, n: u64| (n > 0).then(|| (sq / n as f64).sqrt());
                VehicleSummary {
                    name: name.clone(),
                    role: if self.leaders[i].is_some() {
                        "follower".into()
                    } else {
                        "leader".into()
                    },
                    leader: self.leaders[i].map(|(j, _)| self.names[j].clone()),
                    formation_rms_m: rms(a.formation_sq, a.formation_n),
                    formation_max_m: (a.formation_n > 0).then_some(a.formation_max),
                    tracking_rms_m: rms(a.tracking_sq, a.tracking_n),
                    min_separation_m: a.min_sep.is_finite().then_some(a.min_sep),
                    frames_missed: a.missed,
                    final_state: a.state.to_string(),
                }
            })
            .collect();
        let min_sep = vehicles
            .iter()
            .filter_map(|v| v.min_separation_m)
            .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.min(x))));
        let worst = vehicles
            .iter()
            .filter_map(|v| v.formation_rms_m)
            .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))));
        RunSummary {
            scenario: self.scenario.clone(),
            frames: self.frames,
            duration_s: self.last_time_s,
            trigger_time_s: self.trigger_time_s,
            settle_s: self.settle_s,
            min_separation_m: min_sep,
            worst_formation_rms_m: worst,
            vehicles,
            siblings: self
                .siblings
                .iter()
                .map(|(a, b, predicted, xs)| {
                    let mean = (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64);
                    SiblingSummary {
                        a: self.names[*a].clone(),
                        b: self.names[*b].clone(),
                        predicted_m: *predicted,
                        mean_m: mean,
                        max_deviation_m: mean
                            .map(|m| xs.iter().map(|x| (x - m).abs()).fold(0.0, f64::max)),
                    }
                })
                .collect(),
            faults: self.recovery.finish(),
        }
    }
}

impl RunSummary {
    /// The per-vehicle table, as the launcher prints it.
    pub fn table(&self) -> String {
        let f = |x: Option<f64>| x.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"));
        let mut out = format!(
            "{:<10} {:<9} {:<8} {:>10} {:>10} {:>10} {:>9} {:>7} {:<9}\n",
            "vehicle",
            "role",
            "leader",
            "form.rms",
            "form.max",
            "track.rms",
            "min.sep",
            "missed",
            "state"
        );
        out.push_str(&format!(
            "{:<10} {:<9} {:<8} {:>10} {:>10} {:>10} {:>9} {:>7} {:<9}\n",
            "", "", "", "[m]", "[m]", "[m]", "[m]", "[frames]", ""
        ));
        for v in &self.vehicles {
            out.push_str(&format!(
                "{:<10} {:<9} {:<8} {:>10} {:>10} {:>10} {:>9} {:>7} {:<9}\n",
                v.name,
                v.role,
                v.leader.as_deref().unwrap_or("-"),
                f(v.formation_rms_m),
                f(v.formation_max_m),
                f(v.tracking_rms_m),
                f(v.min_separation_m),
                v.frames_missed,
                v.final_state
            ));
        }
        for s in &self.siblings {
            out.push_str(&format!(
                "followers {} and {}: {} +- {} m apart (Section 2.4 predicts {:.3} m)\n",
                s.a,
                s.b,
                f(s.mean_m),
                f(s.max_deviation_m),
                s.predicted_m
            ));
        }
        out.push_str(&format!(
            "{} frames, {:.2} s sim time; trigger at {}; errors from {} s after it; minimum separation {} m\n",
            self.frames,
            self.duration_s,
            self.trigger_time_s
                .map_or_else(|| "never".to_string(), |t| format!("{t:.2} s")),
            self.settle_s,
            f(self.min_separation_m)
        ));
        if !self.faults.is_empty() {
            out.push_str(&self.faults_table());
        }
        out
    }

    /// The faults section of [`Self::table`]: one line per applied fault and one of its
    /// dependents' reactions ([`crate::recovery`]).
    pub fn faults_table(&self) -> String {
        let f = |x: Option<f64>| x.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"));
        let n = |x: Option<u64>| x.map_or_else(|| "-".to_string(), |v| v.to_string());
        let mut out = format!(
            "faults (back: frames from its end until every airborne follower is in formation within {} m for {} frames):\n",
            self.faults.first().map_or(0.1, |r| r.recovered_within_m),
            crate::recovery::RECOVERED_FRAMES
        );
        out.push_str(&format!(
            "{:<6} {:>8} {:>8} {:>8} {:>10} {:>10} {:<10} {}\n",
            "fault", "applied", "ended", "back", "worst.err", "least.sep", "landed", "what"
        ));
        out.push_str(&format!(
            "{:<6} {:>8} {:>8} {:>8} {:>10} {:>10}\n",
            "", "[frame]", "[frame]", "[frames]", "[m]", "[m]"
        ));
        for r in &self.faults {
            let landed = if r.landed.is_empty() {
                "-".to_string()
            } else {
                r.landed.join(",")
            };
            out.push_str(&format!(
                "{:<6} {:>8} {:>8} {:>8} {:>10} {:>10} {:<10} {}\n",
                r.index
                    .map_or_else(|| "live".to_string(), |i| format!("#{i}")),
                r.applied_frame,
                n(r.ended_frame),
                n(r.frames_to_formation),
                f(r.worst_formation_error_m),
                f(r.least_separation_m),
                landed,
                r.fault
            ));
            let reactions: Vec<String> = r
                .reactions
                .iter()
                .map(|x| match (&x.state, x.frames_after_fault) {
                    (Some(s), Some(k)) => format!("{} {s} after {k}", x.vehicle),
                    _ => format!("{} none", x.vehicle),
                })
                .collect();
            out.push_str(&format!(
                "{:<6} reactions [frames after the fault]: {}\n",
                "",
                if reactions.is_empty() {
                    "no dependent".to_string()
                } else {
                    reactions.join(", ")
                }
            ));
        }
        out
    }
}
