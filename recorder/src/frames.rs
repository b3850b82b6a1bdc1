//! Per-frame alignment of a recording's topics, shared by the report and the figures.

use std::collections::BTreeMap;

use echelon_messages::{Message, Reference, Status, Truth};
use nalgebra::Vector3;

use crate::reader::Recording;

/// Messages by frame number (the last one of each frame wins: a real-time plant publishes
/// several truths per motion-capture frame).
pub(crate) fn by_frame<T: Message>(msgs: &[T]) -> BTreeMap<u64, T> {
    msgs.iter().map(|m| (m.frame(), *m)).collect()
}

/// One vehicle's topics keyed by frame.
#[derive(Debug, Clone, Default)]
pub(crate) struct Aligned {
    pub truth: BTreeMap<u64, Truth>,
    /// References once the virtual vehicle is initialised (what the figures draw).
    pub reference: BTreeMap<u64, Reference>,
    /// Every reference, as the launcher sees them (the summary's samples).
    pub raw_reference: BTreeMap<u64, Reference>,
    pub status: BTreeMap<u64, Status>,
}

impl Aligned {
    /// `‖p_truth - p_ref‖` at `frame`, m.
    pub fn tracking_error(&self, frame: u64) -> Option<f64> {
        let t = self.truth.get(&frame)?;
        let r = self.reference.get(&frame)?;
        Some((t.position() - r.ref_position()).norm())
    }
}

/// Every vehicle of a recording aligned by frame, plus the frame times.
#[derive(Debug, Clone, Default)]
pub(crate) struct Frames {
    /// Vehicle names (scenario order first).
    pub names: Vec<String>,
    /// Per vehicle, same order as `names`.
    pub vehicles: Vec<Aligned>,
    /// Frame -> sim time, s: from the clock, else from truths.
    pub times: BTreeMap<u64, f64>,
}

impl Frames {
    pub fn new(rec: &Recording) -> Self {
        let names = rec.vehicle_order();
        let vehicles: Vec<Aligned> = names
            .iter()
            .map(|n| {
                let t = &rec.vehicles[n];
                // Before its virtual vehicle is initialised (Section 2.6) a follower publishes
                // an all-zero reference: not a position to plot or to track.
                let initialised: Vec<Reference> = t
                    .reference
                    .iter()
                    .filter(|r| r.generator_is_on() || r.position_ned_m != [0.0; 3])
                    .copied()
                    .collect();
                Aligned {
                    truth: by_frame(&t.truth),
                    reference: by_frame(&initialised),
                    raw_reference: by_frame(&t.reference),
                    status: by_frame(&t.status),
                }
            })
            .collect();
        // The frames of the flight are the clock's. A plant publishes its truth for the instant
        // after the last tick too (frame N + 1, which the mocap never published): counted, it
        // made every follower "miss" a frame. Only a recording without a clock (an in-process
        // simulation's) takes its frames from the truths.
        let mut times: BTreeMap<u64, f64> = rec.clock.iter().map(|t| (t.frame, t.time_s)).collect();
        // A flight of a set length (`echelon run`): its frames before that length, as the run's
        // summary counts them; the lockstep clock may have run a few frames on before the stop
        // reached the plants.
        if let Some(d) = rec.flight_duration_s() {
            times.retain(|_, t| *t < d);
        }
        if times.is_empty() {
            for v in &vehicles {
                for (k, t) in &v.truth {
                    times.entry(*k).or_insert(t.time_s);
                }
            }
        }
        Self {
            names,
            vehicles,
            times,
        }
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// `(t, ‖p_a - p_b‖)` for every frame where both have a truth.
    pub fn distance_series(&self, a: usize, b: usize) -> Vec<(f64, f64)> {
        let (va, vb) = (&self.vehicles[a], &self.vehicles[b]);
        va.truth
            .iter()
            .filter_map(|(k, ta)| {
                let tb = vb.truth.get(k)?;
                Some((ta.time_s, (ta.position() - tb.position()).norm()))
            })
            .collect()
    }
}

/// The pairs whose distance the paper looks at: each follower with its leader, and followers
/// of the same leader with each other. `(a, b, relation, designed distance)`.
pub(crate) fn formation_pairs(
    rec: &Recording,
    frames: &Frames,
) -> Vec<(usize, usize, &'static str, Option<f64>)> {
    let offset = |name: &str| -> Option<Vector3<f64>> {
        rec.scenario
            .as_ref()?
            .vehicle(name)?
            .offset_m
            .map(Vector3::from)
    };
    let mut pairs = Vec::new();
    let leaders: Vec<Option<usize>> = frames
        .names
        .iter()
        .map(|n| rec.leader_of(n).and_then(|l| frames.index(&l)))
        .collect();
    for (i, l) in leaders.iter().enumerate() {
        if let Some(l) = *l {
            pairs.push((
                l,
                i,
                "leader-follower",
                offset(&frames.names[i]).map(|d| d.norm()),
            ));
        }
    }
    for i in 0..leaders.len() {
        for j in i + 1..leaders.len() {
            if leaders[i].is_some() && leaders[i] == leaders[j] {
                let design = offset(&frames.names[i])
                    .zip(offset(&frames.names[j]))
                    .map(|(a, b)| (a - b).norm());
                pairs.push((i, j, "followers", design));
            }
        }
    }
    pairs
}
