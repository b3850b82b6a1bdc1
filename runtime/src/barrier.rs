//! The lockstep barrier's bookkeeping, apart from the bus and the clock, so that every rule can
//! be tested alone (the mocap emulator, `crate::mocap`, feeds it what it receives and asks it
//! what to do).
//!
//! Frame `k` may be published when
//! - every plant *in the barrier* has published its truth for frame `k` (or later), and
//! - every *live* observer (recorder, launcher) has acknowledged a frame at least `k - lag`
//!   (before its first acknowledgement the clock may run `lag` frames past the first frame this
//!   emulator publishes: an observer acknowledges frames it received, so it cannot acknowledge
//!   before a frame is out).
//!
//! A plant that stays silent past the barrier timeout is dropped from the barrier (the frame goes
//! out without it); a plant that publishes the awaited frame joins (or rejoins) it, and so does
//! one whose new truth is of the frame just before (it answers the frame just published, so its
//! truth of the awaited one follows: without this, a restarted plant that is a little slower than
//! the others can stay one frame behind the clock for hundreds of frames). An observer
//! silent past its timeout is no longer waited for, and is waited for again as soon as it keeps
//! up or acknowledges a frame it had not acknowledged when it was let go (a restarted recorder,
//! a frozen one thawed): the clock then waits for it to come within `lag` again, or for the
//! timeout once more. Without the second rule a restarted recorder whose first
//! acknowledgements trail the clock by more than `lag` (a lockstep clock runs at several hundred
//! frames a second) was not waited for until it happened to catch up, and lost what it could
//! not take meanwhile (issue 17). The timeouts are the caller's: it calls [`LockstepBarrier::drop_if_silent`] and
//! [`LockstepBarrier::stop_waiting_if_silent`] when they expire, so no rule here reads a clock.
//!
//! ```
//! use echelon_runtime::barrier::{LockstepBarrier, ObserverSeat, PlantSeat};
//!
//! let mut plants = [PlantSeat::seen(4), PlantSeat::seen(3)];
//! let mut barrier = LockstepBarrier::start(plants.iter_mut(), 2);
//! assert_eq!(barrier.frame(), 4); // a restarted emulator continues the plants' numbering
//! assert!(plants[0].in_barrier && !plants[1].in_barrier);
//! assert!(barrier.plants_ready(&plants));
//! barrier.advance();
//! assert!(!barrier.plants_ready(&plants)); // waiting for plant 0's truth of frame 5
//! plants[0].truth(5);
//! assert!(barrier.plants_ready(&plants));
//! let observer = ObserverSeat::new();
//! assert!(barrier.observer_ready(&observer)); // within `lag` of the first frame
//! ```

/// One plant's seat at the barrier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PlantSeat {
    /// The newest frame whose truth this plant published, if any.
    pub last_frame: Option<u64>,
    /// Whether the barrier waits for this plant.
    pub in_barrier: bool,
    /// The newest frame it had published when it was last dropped from the barrier (a truth
    /// newer than this shows it is alive again).
    pub dropped_at: Option<u64>,
}

impl PlantSeat {
    /// A plant whose newest truth is of frame `frame`, not (yet) in the barrier.
    pub fn seen(frame: u64) -> Self {
        Self {
            last_frame: Some(frame),
            in_barrier: false,
            dropped_at: None,
        }
    }

    /// Notes a truth of frame `frame`.
    pub fn truth(&mut self, frame: u64) {
        self.last_frame = Some(frame);
    }
}

/// One observer's seat at the barrier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObserverSeat {
    /// The newest frame this observer acknowledged, if any.
    pub acked: Option<u64>,
    /// Whether the barrier waits for this observer.
    pub live: bool,
    /// The newest frame it had acknowledged when it was let go (`None`: nothing, or never let
    /// go); an acknowledgement past it brings it back.
    pub acked_when_let_go: Option<u64>,
}

impl Default for ObserverSeat {
    fn default() -> Self {
        Self::new()
    }
}

impl ObserverSeat {
    /// An observer that has acknowledged nothing yet and is waited for.
    pub fn new() -> Self {
        Self {
            acked: None,
            live: true,
            acked_when_let_go: None,
        }
    }

    /// Notes an acknowledgement of frame `frame`.
    pub fn ack(&mut self, frame: u64) {
        self.acked = Some(frame);
    }
}

/// The frame the barrier is waiting to publish, and the rules above.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LockstepBarrier {
    frame: u64,
    first_frame: u64,
    observer_lag: u64,
}

impl LockstepBarrier {
    /// Starts at the newest frame any plant has published (0 when none has: a fresh swarm), so a
    /// restarted emulator continues the numbering of plants already flying; the plants at that
    /// frame are in the barrier. `observer_lag` is at least 1.
    pub fn start<'a>(plants: impl Iterator<Item = &'a mut PlantSeat>, observer_lag: u64) -> Self {
        let mut seats: Vec<&'a mut PlantSeat> = plants.collect();
        let frame = seats.iter().filter_map(|p| p.last_frame).max().unwrap_or(0);
        for p in &mut seats {
            p.in_barrier = p.last_frame == Some(frame);
        }
        Self {
            frame,
            first_frame: frame,
            observer_lag: observer_lag.max(1),
        }
    }

    /// The frame to be published next.
    pub fn frame(&self) -> u64 {
        self.frame
    }

    /// After frame [`Self::frame`] was published: wait for the next one.
    pub fn advance(&mut self) {
        self.frame += 1;
    }

    /// A plant outside the barrier that published the awaited frame joins it (a late start or a
    /// restart), and so does one whose truth is of the frame before and newer than its drop
    /// (it answers the frame just published; its truth of the awaited frame follows). Returns
    /// whether it joined now.
    pub fn admit(&self, plant: &mut PlantSeat) -> bool {
        let joins = !plant.in_barrier
            && plant.last_frame.is_some_and(|f| {
                f == self.frame || (f + 1 == self.frame && plant.dropped_at.is_none_or(|d| f > d))
            });
        if joins {
            plant.in_barrier = true;
        }
        joins
    }

    /// Whether this plant lets the frame go: it is not in the barrier, or its truth of the frame
    /// (or a later one) is in.
    pub fn plant_ready(&self, plant: &PlantSeat) -> bool {
        !plant.in_barrier || plant.last_frame.is_some_and(|f| f >= self.frame)
    }

    /// Whether every plant lets the frame go.
    pub fn plants_ready<'a>(&self, plants: impl IntoIterator<Item = &'a PlantSeat>) -> bool {
        plants.into_iter().all(|p| self.plant_ready(p))
    }

    /// Whether this observer keeps up with the frame (see the module doc), live or not.
    pub fn observer_keeps_up(&self, observer: &ObserverSeat) -> bool {
        observer
            .acked
            .map_or(self.frame < self.first_frame + self.observer_lag, |a| {
                a + self.observer_lag >= self.frame
            })
    }

    /// Whether this observer lets the frame go: it is not waited for, or it keeps up.
    pub fn observer_ready(&self, observer: &ObserverSeat) -> bool {
        !observer.live || self.observer_keeps_up(observer)
    }

    /// Whether every observer lets the frame go.
    pub fn observers_ready<'a>(
        &self,
        observers: impl IntoIterator<Item = &'a ObserverSeat>,
    ) -> bool {
        observers.into_iter().all(|o| self.observer_ready(o))
    }

    /// The barrier timeout expired: a plant in the barrier without the frame's truth leaves it.
    /// Returns whether it was dropped now.
    pub fn drop_if_silent(&self, plant: &mut PlantSeat) -> bool {
        let silent = plant.in_barrier && plant.last_frame.is_none_or(|f| f < self.frame);
        if silent {
            plant.in_barrier = false;
            plant.dropped_at = plant.last_frame;
        }
        silent
    }

    /// The observer timeout expired: a live observer that does not keep up is no longer waited
    /// for. Returns whether it was let go now.
    pub fn stop_waiting_if_silent(&self, observer: &mut ObserverSeat) -> bool {
        let silent = observer.live && !self.observer_keeps_up(observer);
        if silent {
            observer.live = false;
            observer.acked_when_let_go = observer.acked;
        }
        silent
    }

    /// An observer no longer waited for that keeps up again, or that acknowledged a frame
    /// past the newest it had acknowledged when it was let go, is waited for again. Returns
    /// whether it came back now.
    pub fn revive(&self, observer: &mut ObserverSeat) -> bool {
        let acked_since = observer
            .acked
            .is_some_and(|a| observer.acked_when_let_go.is_none_or(|l| a > l));
        let back = !observer.live && (self.observer_keeps_up(observer) || acked_since);
        if back {
            observer.live = true;
        }
        back
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A barrier over `plants` (newest frames, `None`: nothing yet) with lag 2.
    fn barrier(plants: &mut [PlantSeat]) -> LockstepBarrier {
        LockstepBarrier::start(plants.iter_mut(), 2)
    }

    #[test]
    fn a_fresh_swarm_starts_at_frame_0_with_every_plant_that_published_it() {
        let mut plants = [PlantSeat::seen(0), PlantSeat::seen(0), PlantSeat::default()];
        let b = barrier(&mut plants);
        assert_eq!(b.frame(), 0);
        assert_eq!(
            plants.map(|p| p.in_barrier),
            [true, true, false],
            "a plant with no truth yet is not waited for"
        );
        assert!(b.plants_ready(&plants));
    }

    #[test]
    fn a_restarted_emulator_continues_the_newest_plant_frame() {
        let mut plants = [PlantSeat::seen(812), PlantSeat::seen(811)];
        let b = barrier(&mut plants);
        assert_eq!(b.frame(), 812);
        assert!(plants[0].in_barrier);
        assert!(!plants[1].in_barrier, "behind: joins when it publishes 812");
    }

    /// Every plant rule, as (plant before, frame awaited, ready?, admitted?, dropped on timeout?).
    #[test]
    fn plant_rules_table() {
        struct Row {
            what: &'static str,
            last: Option<u64>,
            in_barrier: bool,
            dropped_at: Option<u64>,
            ready: bool,
            admitted: bool,
            dropped: bool,
        }
        // The barrier awaits frame 10.
        let rows = [
            Row {
                what: "in the barrier, truth of the frame in",
                last: Some(10),
                in_barrier: true,
                dropped_at: None,
                ready: true,
                admitted: false,
                dropped: false,
            },
            Row {
                what: "in the barrier, truth of a later frame (counts)",
                last: Some(11),
                in_barrier: true,
                dropped_at: None,
                ready: true,
                admitted: false,
                dropped: false,
            },
            Row {
                what: "in the barrier, one frame behind: waited for, dropped on timeout",
                last: Some(9),
                in_barrier: true,
                dropped_at: None,
                ready: false,
                admitted: false,
                dropped: true,
            },
            Row {
                what: "in the barrier, never published: waited for, dropped on timeout",
                last: None,
                in_barrier: true,
                dropped_at: None,
                ready: false,
                admitted: false,
                dropped: true,
            },
            Row {
                what: "outside, publishes the awaited frame: joins",
                last: Some(10),
                in_barrier: false,
                dropped_at: None,
                ready: true,
                admitted: true,
                dropped: false,
            },
            Row {
                what: "outside, one frame behind, never dropped (a late start): joins",
                last: Some(9),
                in_barrier: false,
                dropped_at: None,
                ready: true,
                admitted: true,
                dropped: false,
            },
            Row {
                what: "outside, one frame behind with a truth newer than its drop (restarted, \
                       or frozen and continued): joins",
                last: Some(9),
                in_barrier: false,
                dropped_at: Some(4),
                ready: true,
                admitted: true,
                dropped: false,
            },
            Row {
                what: "outside, one frame behind, nothing new since its drop: does not join \
                       (a silent plant is not waited for again)",
                last: Some(9),
                in_barrier: false,
                dropped_at: Some(9),
                ready: true,
                admitted: false,
                dropped: false,
            },
            Row {
                what: "outside, behind: not waited for, does not join",
                last: Some(3),
                in_barrier: false,
                dropped_at: None,
                ready: true,
                admitted: false,
                dropped: false,
            },
            Row {
                what: "outside, ahead of the frame: does not join (only the awaited frame admits)",
                last: Some(12),
                in_barrier: false,
                dropped_at: None,
                ready: true,
                admitted: false,
                dropped: false,
            },
        ];
        let mut start = [PlantSeat::seen(10)];
        let b = barrier(&mut start);
        assert_eq!(b.frame(), 10);
        for r in rows {
            let seat = PlantSeat {
                last_frame: r.last,
                in_barrier: r.in_barrier,
                dropped_at: r.dropped_at,
            };
            assert_eq!(b.plant_ready(&seat), r.ready, "ready: {}", r.what);
            let mut s = seat;
            assert_eq!(b.admit(&mut s), r.admitted, "admit: {}", r.what);
            assert_eq!(s.in_barrier, r.in_barrier || r.admitted, "{}", r.what);
            let mut s = seat;
            assert_eq!(b.drop_if_silent(&mut s), r.dropped, "timeout: {}", r.what);
            assert_eq!(s.in_barrier, r.in_barrier && !r.dropped, "{}", r.what);
        }
    }

    #[test]
    fn a_dropped_plant_rejoins_when_it_publishes_the_awaited_frame() {
        let mut plants = [PlantSeat::seen(0), PlantSeat::seen(0)];
        let mut b = barrier(&mut plants);
        b.advance(); // awaiting 1
        plants[0].truth(1);
        assert!(!b.plants_ready(&plants));
        assert!(b.drop_if_silent(&mut plants[1]), "silent plant 1 dropped");
        assert!(!b.admit(&mut plants[1]), "silent: not waited for again");
        assert!(b.plants_ready(&plants), "frame 1 goes out without it");
        b.advance(); // awaiting 2
        plants[0].truth(2);
        plants[1].truth(2); // restarted and caught up
        assert!(b.admit(&mut plants[1]));
        b.advance(); // awaiting 3
        plants[0].truth(3);
        assert!(!b.plants_ready(&plants), "back in: waited for again");
    }

    /// A restarted plant a little slower than the clock: its truth is always of the frame just
    /// published when the barrier looks. It is admitted on its first new truth, and the barrier
    /// then waits for its truth of the awaited frame.
    #[test]
    fn a_plant_one_frame_behind_the_clock_is_waited_for_again() {
        let mut plants = [PlantSeat::seen(0), PlantSeat::seen(0)];
        let mut b = barrier(&mut plants);
        b.advance(); // awaiting 1
        plants[0].truth(1);
        assert!(b.drop_if_silent(&mut plants[1]), "killed plant 1 dropped");
        for k in 2..=5 {
            b.advance();
            plants[0].truth(k);
        }
        // Frame 5 awaited; the restarted plant answers frame 4, already out.
        plants[1].truth(4);
        assert!(
            b.admit(&mut plants[1]),
            "one behind with a new truth: joins"
        );
        assert!(!b.plants_ready(&plants), "its truth of frame 5 is awaited");
        plants[1].truth(5);
        assert!(b.plants_ready(&plants));
    }

    /// Observer rules with lag 2, first frame 0: (acked, live, awaited frame, ready?, let go on
    /// timeout?, revived?).
    #[test]
    fn observer_rules_table() {
        /// (what, acked, live, awaited frame, ready?, let go on timeout?, revived?)
        type Row = (&'static str, Option<u64>, bool, u64, bool, bool, bool);
        let rows: [Row; 8] = [
            ("no ack yet, frame 0", None, true, 0, true, false, false),
            (
                "no ack yet, frame 1 (< first + lag)",
                None,
                true,
                1,
                true,
                false,
                false,
            ),
            (
                "no ack yet, frame 2: must have acked",
                None,
                true,
                2,
                false,
                true,
                false,
            ),
            (
                "acked 5, frame 7 (5 + 2 >= 7)",
                Some(5),
                true,
                7,
                true,
                false,
                false,
            ),
            (
                "acked 5, frame 8: too far behind",
                Some(5),
                true,
                8,
                false,
                true,
                false,
            ),
            (
                "let go at 5, no newer ack, behind: not waited for",
                Some(5),
                false,
                8,
                true,
                false,
                false,
            ),
            (
                "let go at 5, acked 6 since (restarted, thawed), behind: waited for again",
                Some(6),
                false,
                9,
                true,
                false,
                true,
            ),
            (
                "let go, caught up: waited for again",
                Some(7),
                false,
                8,
                true,
                false,
                true,
            ),
        ];
        for (what, acked, live, frame, ready, let_go, revived) in rows {
            let mut plants = [PlantSeat::seen(0)];
            let mut b = barrier(&mut plants);
            for _ in 0..frame {
                b.advance();
            }
            // Let go (when not live) after acknowledging frame 5.
            let acked_when_let_go = (!live).then_some(5);
            let seat = ObserverSeat {
                acked,
                live,
                acked_when_let_go,
            };
            assert_eq!(b.observer_ready(&seat), ready, "ready: {what}");
            let mut s = seat;
            assert_eq!(b.stop_waiting_if_silent(&mut s), let_go, "timeout: {what}");
            let mut s = seat;
            assert_eq!(b.revive(&mut s), revived, "revive: {what}");
        }
    }

    #[test]
    fn a_restarted_emulator_gives_a_silent_observer_lag_frames_from_where_it_resumed() {
        let mut plants = [PlantSeat::seen(500)];
        let mut b = barrier(&mut plants);
        let o = ObserverSeat::new();
        assert!(b.observer_ready(&o), "frame 500");
        b.advance();
        assert!(b.observer_ready(&o), "frame 501");
        b.advance();
        assert!(!b.observer_ready(&o), "frame 502 needs an acknowledgement");
        assert!(b.observers_ready([&ObserverSeat {
            acked: Some(500),
            ..ObserverSeat::new()
        }]));
    }

    #[test]
    fn a_restarted_observer_far_behind_is_waited_for_from_its_first_acknowledgement() {
        let mut plants = [PlantSeat::seen(0)];
        let mut b = barrier(&mut plants);
        let mut o = ObserverSeat::new();
        o.ack(0);
        for _ in 0..10 {
            b.advance();
        }
        assert!(
            b.stop_waiting_if_silent(&mut o),
            "killed at 0: let go at 10"
        );
        for _ in 0..90 {
            b.advance();
        }
        assert!(
            b.observer_ready(&o) && !b.revive(&mut o),
            "nothing new at 100"
        );
        o.ack(60); // restarted: its first acknowledgement, 40 frames behind the clock
        assert!(
            b.revive(&mut o),
            "an acknowledgement since it was let go brings it back"
        );
        assert!(
            !b.observer_ready(&o),
            "frame 100 waits for it to come within lag"
        );
        o.ack(98);
        assert!(b.observer_ready(&o));
        // Frozen again: let go after the timeout, with its newest acknowledgement noted.
        for _ in 0..10 {
            b.advance();
        }
        assert!(b.stop_waiting_if_silent(&mut o));
        assert_eq!(o.acked_when_let_go, Some(98));
        assert!(
            !b.revive(&mut o),
            "the same acknowledgement does not bring it back"
        );
        o.ack(99);
        assert!(b.revive(&mut o), "thawed: a newer one does");
    }

    #[test]
    fn a_lag_of_zero_is_taken_as_one() {
        let mut plants = [PlantSeat::seen(0)];
        let mut b = LockstepBarrier::start(plants.iter_mut(), 0);
        let mut o = ObserverSeat::new();
        assert!(b.observer_ready(&o), "frame 0 may go out before any ack");
        b.advance();
        assert!(!b.observer_ready(&o));
        o.ack(0);
        assert!(b.observer_ready(&o));
    }
}
