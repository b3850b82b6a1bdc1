//! Motion-capture faults: what the motion-capture emulator does to one vehicle's poses when a
//! fault `untracked`, `noise` or `latency` ([`crate::faults`]) is applied to it, as a pure
//! per-frame model. The emulator (`echelon-runtime`'s `mocap` module) takes the fault events off
//! the fault topic, hands each to [`MocapFaults::schedule`], asks [`MocapFaults::changes`] once
//! per frame which faults start and end there (its log lines), and passes every measurement of
//! [`crate::mocap::BodyTracker`] through [`MocapFaults::apply`], publishing what comes out.
//!
//! A fault applied at frame `F` with a span of `S` frames ([`FaultOccurrence::span_frames`])
//! acts on the vehicle's measurements of frames `[F, F + S)`; outside them the stream is the one
//! a run without the fault has, draw for draw:
//! - **untracked**: every measurement of the span is marked untracked and repeats the last
//!   tracked values the vehicle's stream carried, which is what a VICON reports of an occluded
//!   body and what the emulator's own dropouts do ([`crate::mocap`]). The base measurement and
//!   its noise are still drawn (and thrown away), so the base noise stream after the span is
//!   unchanged.
//! - **noise**: extra zero-mean Gaussian noise of standard deviation `value` m on each position
//!   coordinate of each tracked measurement of the span, from a stream of its own
//!   ([`FaultNoise`]: ChaCha8 seeded from the run's seed, the fault's `[[faults]]` index, or the
//!   frame of a live injection, and the vehicle's name). One 3-vector is drawn per measurement
//!   of the span, tracked or not; the base noise stream is untouched.
//! - **latency** (`value` = n frames): a transport delay. The measurement of frame `k` of the
//!   span is delivered at frame `k + n` **with its own frame number and time**, as a VICON
//!   DataStream client behind a congested link sees it: the frame numbers and time codes are
//!   the cameras', only the arrival is late. Nothing new arrives for the vehicle in the first `n`
//!   frames of the span. At the end of the span (frame `F + S`) the measurements still in the
//!   line are delivered at once, oldest first, before that frame's own: a link that clears
//!   delivers its backlog in a burst, and from then on the stream is on time. So the
//!   measurements of frames `[F, F + S - n)` are exactly `n` frames late and those of
//!   `[F + S - n, F + S)` arrive at frame `F + S`. The frame numbers a receiver sees never go
//!   backwards (the bus would reject them). This differs on purpose from the scenario's
//!   `mocap.latency_frames`, which reports a measurement under the frame it is delivered in
//!   (a system's processing latency, invisible in its frame numbers). A brain that receives a
//!   pose of an earlier frame that it has not used yet uses it, once, for what it is: a
//!   measurement of that earlier instant (its filters take its time), counted in
//!   `frames_late`; poses stamped after the current frame are still rejected.
//!
//! Faults of one vehicle compose in a fixed order: noise first, untracked over it, latency last
//! (it delays what the others made); of two latencies at once, the larger acts.
//!
//! **When.** The emulator takes the fault events right before it composes each frame (after
//! the lockstep barrier lets that frame go). An event for a frame not composed yet waits for it:
//! in lockstep the launcher publishes it before it acknowledges the frame that would let its
//! frame out, so it acts exactly at its frame, and two runs with the same seed are identical.
//! An event whose frame is already past (a live injection) acts from the frame being composed
//! for the rest of its span ([`MocapFault::late_by`] says by how much it was late); one whose
//! span is already over, or whose value makes no sense, is refused ([`Schedule::Refused`]).
//! Only `applied` events count: the emulator ends a fault itself when its span is over.

use crate::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};
use crate::mocap::{Measurement, name_hash};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::{BTreeMap, VecDeque};
use std::fmt;

/// The longest latency fault, frames (the scenario's `latency_s` is held to it as well).
pub const MAX_LATENCY_FRAMES: u32 = 250;

/// What a motion-capture fault does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MocapFaultKind {
    /// The vehicle is not tracked.
    Untracked,
    /// Extra Gaussian position noise of this standard deviation, m.
    Noise {
        /// Standard deviation of each position coordinate's extra noise, m.
        sigma_m: f64,
    },
    /// Each measurement is delivered this many frames late.
    Latency {
        /// The delay, frames (1 to [`MAX_LATENCY_FRAMES`]).
        frames: u32,
    },
}

impl MocapFaultKind {
    /// The action it comes from.
    pub fn action(self) -> ActionKind {
        match self {
            Self::Untracked => ActionKind::Untracked,
            Self::Noise { .. } => ActionKind::Noise,
            Self::Latency { .. } => ActionKind::Latency,
        }
    }
}

/// A scheduled motion-capture fault of one vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct MocapFault {
    /// The vehicle whose poses it acts on.
    pub vehicle: String,
    /// What it does.
    pub kind: MocapFaultKind,
    /// Its `[[faults]]` index, `None` for a live injection.
    pub index: Option<usize>,
    /// The frame its event was for.
    pub frame: u64,
    /// The first frame it acts on: `frame`, or for an event that arrived late the frame being
    /// composed when it arrived.
    pub from: u64,
    /// The first frame after its span, `frame + span_frames`.
    pub until: u64,
    /// How many frames after its own frame it arrived (0: on time).
    pub late_by: u64,
}

impl MocapFault {
    /// The number of frames it acts on.
    pub fn frames(&self) -> u64 {
        self.until - self.from
    }
}

impl fmt::Display for MocapFault {
    /// "f1 untracked from frame 1500 for 100 frames", with the noise's sigma or the latency, and
    /// when it came late, its own frame.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {} from frame {} for {} frames",
            self.vehicle,
            self.kind.action(),
            self.from,
            self.frames()
        )?;
        match self.kind {
            MocapFaultKind::Untracked => {}
            MocapFaultKind::Noise { sigma_m } => write!(f, ", sigma {sigma_m} m")?,
            MocapFaultKind::Latency { frames } => write!(f, ", each pose {frames} frames late")?,
        }
        if self.late_by > 0 {
            write!(
                f,
                " (injected for frame {}: it arrived {} frames late and acts for the rest of its span)",
                self.frame, self.late_by
            )?;
        }
        Ok(())
    }
}

/// What [`MocapFaults::schedule`] made of an event.
#[derive(Debug, Clone, PartialEq)]
pub enum Schedule {
    /// Not the application of a motion-capture fault (another action, or phase `ended` or
    /// `restarted`): nothing to do.
    NotMine,
    /// A motion-capture fault that cannot act; the text says why.
    Refused(String),
    /// Scheduled: it acts on the frames `[from, until)`.
    Scheduled(MocapFault),
}

/// A fault starting or ending at a frame (see [`MocapFaults::changes`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    /// It acts from this frame on.
    Started(MocapFault),
    /// Its span is over: this frame is the first without it.
    Ended(MocapFault),
}

/// The extra position noise of one `noise` fault: its own ChaCha8 stream (see the module doc).
#[derive(Debug, Clone)]
pub struct FaultNoise {
    rng: ChaCha8Rng,
    normal: Normal<f64>,
}

/// The seed of a noise fault's stream: the run's `seed`, the fault's `[[faults]]` `index` (a
/// live injection, without one, uses its `frame`) and the `vehicle`'s name, mixed so that it
/// is none of the base streams (`seed ^ name_hash(vehicle)`, [`crate::mocap::BodyTracker`]).
pub fn fault_noise_seed(seed: u64, index: Option<usize>, frame: u64, vehicle: &str) -> u64 {
    let key = match index {
        Some(i) => i as u64 + 1,
        None => frame | 1 << 63,
    };
    seed ^ name_hash(vehicle).rotate_left(29)
        ^ key.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ 0x6E6F_6973_652D_6674 // "noise-ft"
}

impl FaultNoise {
    /// The stream of a noise fault of standard deviation `sigma_m` (see [`fault_noise_seed`]);
    /// `None` unless `sigma_m` is finite and positive.
    pub fn new(
        seed: u64,
        index: Option<usize>,
        frame: u64,
        vehicle: &str,
        sigma_m: f64,
    ) -> Option<Self> {
        if !(sigma_m.is_finite() && sigma_m > 0.0) {
            return None;
        }
        Some(Self {
            rng: ChaCha8Rng::seed_from_u64(fault_noise_seed(seed, index, frame, vehicle)),
            normal: Normal::new(0.0, sigma_m).ok()?,
        })
    }

    /// The next draw: one value per coordinate (x, y, z), m.
    pub fn sample(&mut self) -> Vector3<f64> {
        let n = &self.normal;
        let rng = &mut self.rng;
        Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng))
    }
}

#[derive(Debug, Clone)]
struct Active {
    fault: MocapFault,
    noise: Option<FaultNoise>,
    started: bool,
}

impl Active {
    fn acts_at(&self, frame: u64) -> bool {
        (self.fault.from..self.fault.until).contains(&frame)
    }
}

/// One vehicle's faults, its latency line and the last tracked values it carried.
#[derive(Debug, Clone, Default)]
struct VehicleFaults {
    active: Vec<Active>,
    /// Measurements waiting for their frame of delivery, oldest first: (due frame, measurement).
    line: VecDeque<(u64, Measurement)>,
    last_tracked: Option<Measurement>,
}

impl VehicleFaults {
    fn apply(&mut self, frame: u64, m: Option<Measurement>, out: &mut Vec<Measurement>) {
        let mut untracked = false;
        let mut delay = 0u32;
        let mut m = m;
        for a in self
            .active
            .iter_mut()
            .filter(|a| (a.fault.from..a.fault.until).contains(&frame))
        {
            match a.fault.kind {
                MocapFaultKind::Untracked => untracked = true,
                MocapFaultKind::Latency { frames } => delay = delay.max(frames),
                MocapFaultKind::Noise { .. } => {
                    if let (Some(noise), Some(m)) = (&mut a.noise, &mut m) {
                        let d = noise.sample();
                        if m.tracked {
                            m.position_m += d;
                        }
                    }
                }
            }
        }
        if let Some(m) = &mut m {
            if untracked {
                *m = match self.last_tracked {
                    Some(last) => Measurement {
                        frame: m.frame,
                        time_s: m.time_s,
                        tracked: false,
                        ..last
                    },
                    // Never tracked: nothing to repeat (as the tracker's dropouts).
                    None => Measurement {
                        frame: m.frame,
                        time_s: m.time_s,
                        tracked: false,
                        position_m: Vector3::zeros(),
                        attitude: nalgebra::UnitQuaternion::identity(),
                        velocity_mps: None,
                        acceleration_mps2: None,
                        angular_velocity_radps: None,
                    },
                };
            } else if m.tracked {
                self.last_tracked = Some(*m);
            }
        }
        if delay == 0 && self.line.is_empty() {
            out.extend(m);
            return;
        }
        if let Some(m) = m {
            self.line.push_back((frame + u64::from(delay), m));
        }
        while let Some((due, _)) = self.line.front() {
            if delay > 0 && *due > frame {
                break;
            }
            out.extend(self.line.pop_front().map(|(_, m)| m));
        }
    }
}

/// Every vehicle's motion-capture faults (see the module doc).
#[derive(Debug, Clone)]
pub struct MocapFaults {
    seed: u64,
    vehicles: BTreeMap<String, VehicleFaults>,
}

impl MocapFaults {
    /// No fault yet, in a run seeded with `seed` (the noise faults' streams).
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            vehicles: BTreeMap::new(),
        }
    }

    /// Takes an event that arrived while frame `now` is being composed (not published yet):
    /// schedules an applied `untracked`, `noise` or `latency` fault for its frame, or from
    /// `now` when its frame is past.
    pub fn schedule(&mut self, o: &FaultOccurrence, now: u64) -> Schedule {
        if o.phase != Phase::Applied || !o.action.by_mocap() {
            return Schedule::NotMine;
        }
        let what = format!("{} {} at frame {}", o.target, o.action, o.frame);
        let FaultTarget::Vehicle(vehicle) = &o.target else {
            return Schedule::Refused(format!(
                "{what}: a motion-capture fault's target is a vehicle's name, not a process"
            ));
        };
        if o.span_frames == 0 {
            return Schedule::Refused(format!("{what}: its span is 0 frames"));
        }
        let kind = match o.action {
            ActionKind::Noise => {
                if !(o.value.is_finite() && o.value > 0.0) {
                    return Schedule::Refused(format!(
                        "{what}: sigma must be finite and > 0 m, got {}",
                        o.value
                    ));
                }
                MocapFaultKind::Noise { sigma_m: o.value }
            }
            ActionKind::Latency => {
                let n = o.value.round();
                if !(o.value.is_finite()
                    && (o.value - n).abs() < 1e-6
                    && (1.0..=f64::from(MAX_LATENCY_FRAMES)).contains(&n))
                {
                    return Schedule::Refused(format!(
                        "{what}: the latency must be a whole number of frames, 1 to {MAX_LATENCY_FRAMES}, got {}",
                        o.value
                    ));
                }
                MocapFaultKind::Latency { frames: n as u32 }
            }
            _ => MocapFaultKind::Untracked,
        };
        let until = o.frame.saturating_add(u64::from(o.span_frames));
        if until <= now {
            return Schedule::Refused(format!(
                "{what}: its span ended at frame {until}, before frame {now}, the next to be published"
            ));
        }
        let fault = MocapFault {
            vehicle: vehicle.clone(),
            kind,
            index: o.index,
            frame: o.frame,
            from: o.frame.max(now),
            until,
            late_by: now.saturating_sub(o.frame),
        };
        let noise = match kind {
            MocapFaultKind::Noise { sigma_m } => {
                FaultNoise::new(self.seed, o.index, o.frame, vehicle, sigma_m)
            }
            _ => None,
        };
        self.vehicles
            .entry(vehicle.clone())
            .or_default()
            .active
            .push(Active {
                fault: fault.clone(),
                noise,
                started: false,
            });
        Schedule::Scheduled(fault)
    }

    /// The faults that start at `frame` or end there (the first frame after their span), in
    /// the order they were scheduled, ends first; the ended ones are forgotten. Call it once per
    /// frame, before [`MocapFaults::apply`] for that frame.
    pub fn changes(&mut self, frame: u64) -> Vec<Change> {
        let mut out = Vec::new();
        for v in self.vehicles.values_mut() {
            v.active.retain(|a| {
                let over = a.fault.until <= frame;
                if over {
                    out.push(Change::Ended(a.fault.clone()));
                }
                !over
            });
        }
        for v in self.vehicles.values_mut() {
            for a in &mut v.active {
                if !a.started && a.acts_at(frame) {
                    a.started = true;
                    out.push(Change::Started(a.fault.clone()));
                }
            }
        }
        out
    }

    /// Passes `vehicle`'s measurement of `frame` (`None` when the tracker has none, e.g. while
    /// its own latency line fills) through the faults acting on it, and appends to `out` what
    /// the emulator publishes for it this frame, oldest first: nothing, one measurement, or
    /// (when a latency ends) a latency line's backlog and then this frame's.
    pub fn apply(
        &mut self,
        vehicle: &str,
        frame: u64,
        m: Option<Measurement>,
        out: &mut Vec<Measurement>,
    ) {
        // Every vehicle's last tracked values are kept from its first frame (an untracked
        // fault repeats them), so each one has its entry.
        match self.vehicles.get_mut(vehicle) {
            Some(v) => v.apply(frame, m, out),
            None => self
                .vehicles
                .entry(vehicle.to_string())
                .or_default()
                .apply(frame, m, out),
        }
    }

    /// Whether any fault is scheduled or acting.
    pub fn is_empty(&self) -> bool {
        self.vehicles.values().all(|v| v.active.is_empty())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn event(action: ActionKind, frame: u64, span: u32, value: f64) -> FaultOccurrence {
        FaultOccurrence {
            frame,
            time_s: frame as f64 * 0.02,
            index: Some(0),
            action,
            target: FaultTarget::Vehicle("f1".into()),
            phase: Phase::Applied,
            span_frames: span,
            value,
        }
    }

    /// The measurement of frame `k`: tracked, at x = k m.
    fn measured(k: u64) -> Measurement {
        Measurement {
            frame: k,
            time_s: k as f64 * 0.02,
            tracked: true,
            position_m: Vector3::new(k as f64, 0.0, -1.0),
            attitude: UnitQuaternion::identity(),
            velocity_mps: None,
            acceleration_mps2: None,
            angular_velocity_radps: None,
        }
    }

    /// Runs frames `0..n` for f1 and returns, per frame, what was published.
    fn fly(faults: &mut MocapFaults, n: u64) -> Vec<Vec<Measurement>> {
        (0..n)
            .map(|k| {
                faults.changes(k);
                let mut out = Vec::new();
                faults.apply("f1", k, Some(measured(k)), &mut out);
                out
            })
            .collect()
    }

    #[test]
    fn untracked_marks_its_span_and_repeats_the_last_tracked_values() {
        let mut f = MocapFaults::new(1);
        let mut out: Vec<Vec<Measurement>> = Vec::new();
        for k in 0..20 {
            if k == 3 {
                // Scheduled once the vehicle has flown a few frames.
                assert!(matches!(
                    f.schedule(&event(ActionKind::Untracked, 10, 5, 0.0), 3),
                    Schedule::Scheduled(_)
                ));
            }
            f.changes(k);
            let mut o = Vec::new();
            f.apply("f1", k, Some(measured(k)), &mut o);
            out.push(o);
        }
        for (k, o) in out.iter().enumerate() {
            let k = k as u64;
            assert_eq!(o.len(), 1, "frame {k}");
            let m = o[0];
            assert_eq!(m.frame, k);
            let inside = (10..15).contains(&k);
            assert_eq!(m.tracked, !inside, "frame {k}");
            let x = if inside { 9.0 } else { k as f64 };
            assert_eq!(m.position_m.x, x, "frame {k}");
        }
        assert!(f.is_empty());
    }

    #[test]
    fn noise_is_its_own_reproducible_stream_and_only_in_its_span() {
        let mut f = MocapFaults::new(7);
        f.schedule(&event(ActionKind::Noise, 5, 100, 0.05), 0);
        let out = fly(&mut f, 110);
        let mut expected = FaultNoise::new(7, Some(0), 5, "f1", 0.05).expect("noise");
        let mut sq = 0.0;
        for (k, o) in out.iter().enumerate() {
            let k = k as u64;
            let d = o[0].position_m - measured(k).position_m;
            if (5..105).contains(&k) {
                let e = expected.sample();
                assert!((d - e).norm() < 1e-12, "frame {k}: {d:?} != {e:?}");
                sq += d.norm_squared();
            } else {
                assert_eq!(d, Vector3::zeros(), "frame {k}");
            }
        }
        let rms = (sq / 300.0).sqrt();
        assert!((0.04..0.06).contains(&rms), "rms {rms}");
        // Another fault index or vehicle: another stream.
        let other = FaultNoise::new(7, Some(1), 5, "f1", 0.05)
            .expect("noise")
            .sample();
        let again = FaultNoise::new(7, Some(0), 5, "f1", 0.05)
            .expect("noise")
            .sample();
        assert_ne!(other, again);
        assert_ne!(
            FaultNoise::new(7, Some(0), 5, "f2", 0.05)
                .expect("noise")
                .sample(),
            again
        );
    }

    /// Latency n = 3 over frames [10, 20): frame k of [10, 17) is published at k + 3; nothing
    /// at 10..13; the backlog 17, 18, 19 arrives at 20 before 20's own; on time otherwise.
    #[test]
    fn latency_delays_each_pose_with_its_own_frame_and_flushes_at_the_end() {
        let mut f = MocapFaults::new(1);
        f.schedule(&event(ActionKind::Latency, 10, 10, 3.0), 0);
        let out = fly(&mut f, 25);
        let frames = |k: usize| out[k].iter().map(|m| m.frame).collect::<Vec<_>>();
        for k in 0..10 {
            assert_eq!(frames(k), vec![k as u64]);
        }
        for k in 10..13 {
            assert!(frames(k).is_empty(), "frame {k}: {:?}", frames(k));
        }
        for k in 13..20 {
            assert_eq!(frames(k), vec![k as u64 - 3], "frame {k}");
        }
        assert_eq!(frames(20), vec![17, 18, 19, 20]);
        for k in 21..25 {
            assert_eq!(frames(k), vec![k as u64]);
        }
        // Content and time are those of their own frame.
        assert_eq!(out[15][0].position_m.x, 12.0);
        assert_eq!(out[15][0].time_s, 12.0 * 0.02);
        let all: Vec<u64> = out.iter().flatten().map(|m| m.frame).collect();
        assert!(all.windows(2).all(|w| w[0] < w[1]), "never backwards");
        assert_eq!(all.len(), 25, "none lost");
    }

    #[test]
    fn a_late_event_acts_for_the_rest_of_its_span_and_a_past_one_is_refused() {
        let mut f = MocapFaults::new(1);
        let Schedule::Scheduled(s) = f.schedule(&event(ActionKind::Untracked, 10, 5, 0.0), 12)
        else {
            panic!("not scheduled");
        };
        assert_eq!((s.from, s.until, s.late_by, s.frames()), (12, 15, 2, 3));
        assert_eq!(
            s.to_string(),
            "f1 untracked from frame 12 for 3 frames (injected for frame 10: it arrived 2 frames late and acts for the rest of its span)"
        );
        assert!(matches!(
            f.schedule(&event(ActionKind::Untracked, 10, 5, 0.0), 15),
            Schedule::Refused(_)
        ));
        let changes: Vec<Vec<Change>> = (12..16).map(|k| f.changes(k)).collect();
        assert!(matches!(&changes[0][..], [Change::Started(a)] if a.from == 12));
        assert!(changes[1].is_empty() && changes[2].is_empty());
        assert!(matches!(&changes[3][..], [Change::Ended(a)] if a.until == 15));
    }

    #[test]
    fn other_events_and_bad_values_are_not_scheduled() {
        let mut f = MocapFaults::new(1);
        assert_eq!(
            f.schedule(&event(ActionKind::Flood, 10, 5, 100.0), 0),
            Schedule::NotMine
        );
        let mut ended = event(ActionKind::Untracked, 10, 5, 0.0);
        ended.phase = Phase::Ended;
        assert_eq!(f.schedule(&ended, 0), Schedule::NotMine);
        for (a, v) in [
            (ActionKind::Latency, 0.5),
            (ActionKind::Latency, 0.0),
            (ActionKind::Latency, 251.0),
            (ActionKind::Noise, -1.0),
            (ActionKind::Noise, f64::NAN),
        ] {
            assert!(
                matches!(f.schedule(&event(a, 10, 5, v), 0), Schedule::Refused(_)),
                "{a} {v}"
            );
        }
        assert!(matches!(
            f.schedule(&event(ActionKind::Untracked, 10, 0, 0.0), 0),
            Schedule::Refused(_)
        ));
        let mut on_process = event(ActionKind::Untracked, 10, 5, 0.0);
        on_process.target = FaultTarget::Brain("f1".into());
        assert!(matches!(f.schedule(&on_process, 0), Schedule::Refused(_)));
        assert!(f.is_empty());
        let mut out = Vec::new();
        f.apply("f1", 3, Some(measured(3)), &mut out);
        assert_eq!(out, vec![measured(3)]);
    }

    #[test]
    fn faults_compose_noise_then_untracked_then_latency() {
        let mut f = MocapFaults::new(1);
        f.schedule(&event(ActionKind::Noise, 0, 10, 0.1), 0);
        f.schedule(&event(ActionKind::Untracked, 4, 2, 0.0), 0);
        f.schedule(&event(ActionKind::Latency, 2, 6, 2.0), 0);
        let out = fly(&mut f, 10);
        let published: Vec<(u64, bool)> =
            out.iter().flatten().map(|m| (m.frame, m.tracked)).collect();
        assert_eq!(
            published,
            vec![
                (0, true),
                (1, true),
                (2, true),
                (3, true),
                (4, false),
                (5, false),
                (6, true),
                (7, true),
                (8, true),
                (9, true)
            ]
        );
        assert!(out[2].is_empty() && out[3].is_empty());
        assert_eq!(out[8].len(), 3, "the backlog at the end of the latency");
        // Untracked repeats frame 3's noisy values.
        let m3 = out
            .iter()
            .flatten()
            .find(|m| m.frame == 3)
            .copied()
            .expect("3");
        let m4 = out
            .iter()
            .flatten()
            .find(|m| m.frame == 4)
            .copied()
            .expect("4");
        assert_eq!(m4.position_m, m3.position_m);
        assert_ne!(m3.position_m, measured(3).position_m);
    }
}
