//! The receive-side frame check of a [`Subscriber`](crate::Subscriber): frames that go
//! backwards are rejected, restarted publishers and frame sources are recognised.

/// How many replaced publishers a subscriber remembers (to reject their leftovers).
const SUPERSEDED_MEMORY: usize = 4;

/// The receive-side frame check of a [`Subscriber`](crate::Subscriber).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct FrameFilter {
    /// (publisher id, frame) of the last accepted sample.
    last: Option<(u128, u64)>,
    /// Publishers replaced by a restarted one, newest first.
    superseded: [Option<u128>; SUPERSEDED_MEMORY],
}

/// The verdict of [`FrameFilter::check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Verdict {
    Accept,
    Restart,
    Backwards,
    Superseded,
}

impl FrameFilter {
    fn supersede(&mut self, origin: u128) {
        if self.superseded.contains(&Some(origin)) {
            return;
        }
        self.superseded.rotate_right(1);
        self.superseded[0] = Some(origin);
    }

    pub(crate) fn check(&mut self, origin: u128, frame: u64) -> Verdict {
        if self.superseded.contains(&Some(origin)) {
            return Verdict::Superseded;
        }
        let verdict = match self.last {
            None => Verdict::Accept,
            Some((last_origin, last_frame)) if last_origin == origin => {
                if frame >= last_frame {
                    Verdict::Accept
                } else if frame <= last_frame / 2 {
                    Verdict::Restart
                } else {
                    Verdict::Backwards
                }
            }
            Some((last_origin, last_frame)) => {
                // A new publisher replaces the previous one (one publisher per topic).
                self.supersede(last_origin);
                if frame >= last_frame {
                    Verdict::Accept
                } else {
                    Verdict::Restart
                }
            }
        };
        if verdict != Verdict::Backwards {
            self.last = Some((origin, frame));
        }
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_filter_rules() {
        let mut f = FrameFilter::default();
        assert_eq!(f.check(1, 10), Verdict::Accept);
        assert_eq!(f.check(1, 10), Verdict::Accept);
        assert_eq!(f.check(1, 8), Verdict::Backwards);
        assert_eq!(f.check(1, 11), Verdict::Accept);
        // same port, frame source restarted: much lower
        assert_eq!(f.check(1, 2), Verdict::Restart);
        assert_eq!(f.check(1, 3), Verdict::Accept);
        // a new port (restarted process) may start lower
        assert_eq!(f.check(2, 1), Verdict::Restart);
        // the old port's leftovers are rejected
        assert_eq!(f.check(1, 100), Verdict::Superseded);
        assert_eq!(f.check(2, 2), Verdict::Accept);
    }
}
