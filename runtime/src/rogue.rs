//! Rogue publishers: the faults `flood` and `nan` ([`echelon_core::faults`]), played by a
//! process that does not own the topic it publishes on (the launcher, or `echelon inject`).
//!
//! - `flood`: `value` (the fault's `per_frame`) foreign commands on vehicle v's command topic
//!   `<swarm>/v/cmd` every frame of the span, well-formed and stamped with the current frame and
//!   time, as a second brain would send them: thrust and body rates (mode 1), no thrust and a
//!   roll rate of [`FLOOD_ROLL_RATE_RADPS`], which would cut the motors and roll the airframe
//!   over if the plant obeyed.
//! - `nan`: one pose full of NaN every frame of the span on v's pose topic `<swarm>/v/pose`
//!   (marked tracked, with rates, stamped with the current frame and time).
//!
//! The receivers take those topics from their owners alone (`echelon_bus::Bus::subscriber_owned_by`:
//! a plant its brain's commands, a brain the mocap emulator's poses), so the flight must not
//! notice: the plant's log says once "plant v: ignoring commands on ... from pid P: only vehicle
//! v's brain (pid B) publishes them" and at its end "plant v: ignored N commands on ... from
//! foreign publishers: pid P (N)"; every brain that reads v's poses (v's own, and its followers')
//! says the same of "poses". A receiver without an owner check (the recorder) refuses the NaN
//! poses as non-finite, and records the flood's commands.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use echelon_bus::Bus;
//! use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};
//! use echelon_runtime::rogue::Rogue;
//!
//! let bus = Bus::open("lab", "launcher")?;
//! let flood = FaultOccurrence {
//!     frame: 1500,
//!     time_s: 30.0,
//!     index: Some(0),
//!     action: ActionKind::Flood,
//!     target: FaultTarget::Vehicle("f1".into()),
//!     phase: Phase::Applied,
//!     span_frames: 250,
//!     value: 100.0,
//! };
//! let mut rogue = Rogue::open(&bus, &flood)?;
//! for frame in 1500..rogue.ends_at() {
//!     rogue.publish_frame(frame, frame as f64 * 0.02)?; // on each of the clock's frames
//! }
//! # Ok(())
//! # }
//! ```

use echelon_bus::{Bus, PublishError, Publisher, PublisherOpenError, TopicKind};
use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget};
use echelon_messages::{Command, CommandMode, Pose};
use std::fmt;

/// The roll rate of a flood's commands, rad/s (with no thrust: harmful if obeyed).
pub const FLOOD_ROLL_RATE_RADPS: f64 = 3.0;
/// The most commands a flood publishes per frame (the scenario's `per_frame` bound).
pub const MAX_PER_FRAME: u32 = 10_000;

/// Why a rogue publisher cannot be opened or publish.
#[derive(Debug)]
pub enum RogueError {
    /// The occurrence is not a rogue publisher's (`flood` or `nan`).
    NotRogue {
        /// Its action.
        action: ActionKind,
    },
    /// Its target is not a vehicle's name.
    NotAVehicle {
        /// Its action.
        action: ActionKind,
        /// Its target.
        target: FaultTarget,
    },
    /// Its span is 0 frames.
    NoSpan {
        /// Its action.
        action: ActionKind,
        /// Its vehicle.
        vehicle: String,
    },
    /// A flood's commands per frame (`value`) is not a whole number from 1 to
    /// [`MAX_PER_FRAME`].
    BadPerFrame {
        /// The value.
        value: f64,
    },
    /// The publisher could not be opened.
    Open {
        /// `<swarm>/<vehicle>/<kind>`'s vehicle and kind.
        topic: String,
        /// What the bus said.
        source: PublisherOpenError,
    },
    /// A sample could not be published.
    Publish {
        /// The topic's service name.
        topic: String,
        /// What the bus said.
        source: PublishError,
    },
}

impl fmt::Display for RogueError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotRogue { action } => write!(
                f,
                "action {action:?} is not a rogue publisher's (\"flood\" or \"nan\")",
                action = action.as_str()
            ),
            Self::NotAVehicle { action, target } => write!(
                f,
                "{action}: the target must be a vehicle's name, got {:?}",
                target.to_string()
            ),
            Self::NoSpan { action, vehicle } => {
                write!(f, "{vehicle} {action}: its span is 0 frames")
            }
            Self::BadPerFrame { value } => write!(
                f,
                "flood: the commands per frame must be a whole number from 1 to {MAX_PER_FRAME}, got {value}"
            ),
            Self::Open { topic, source } => {
                write!(f, "opening a rogue publisher on {topic}: {source}")
            }
            Self::Publish { topic, source } => write!(f, "publishing on {topic}: {source}"),
        }
    }
}

impl std::error::Error for RogueError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Open { source, .. } => Some(source),
            Self::Publish { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The vehicle of a valid rogue occurrence, and a flood's commands per frame (`None`: `nan`).
fn checked(o: &FaultOccurrence) -> Result<(&str, Option<u32>), RogueError> {
    if !matches!(o.action, ActionKind::Flood | ActionKind::Nan) {
        return Err(RogueError::NotRogue { action: o.action });
    }
    let FaultTarget::Vehicle(vehicle) = &o.target else {
        return Err(RogueError::NotAVehicle {
            action: o.action,
            target: o.target.clone(),
        });
    };
    if o.span_frames == 0 {
        return Err(RogueError::NoSpan {
            action: o.action,
            vehicle: vehicle.clone(),
        });
    }
    if o.action == ActionKind::Nan {
        return Ok((vehicle, None));
    }
    let n = o.value.round();
    if !(o.value.is_finite()
        && (o.value - n).abs() < 1e-9
        && (1.0..=f64::from(MAX_PER_FRAME)).contains(&n))
    {
        return Err(RogueError::BadPerFrame { value: o.value });
    }
    Ok((vehicle, Some(n as u32)))
}

enum Port {
    Flood {
        cmd: Publisher<Command>,
        per_frame: u32,
    },
    Nan {
        pose: Publisher<Pose>,
    },
}

/// A rogue publisher on one vehicle's topic for the span of its fault (see the module doc).
pub struct Rogue {
    port: Port,
    vehicle: String,
    from: u64,
    until: u64,
    published: u64,
}

impl fmt::Debug for Rogue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Rogue")
            .field("action", &self.action())
            .field("vehicle", &self.vehicle)
            .field("from", &self.from)
            .field("until", &self.until)
            .field("published", &self.published)
            .finish()
    }
}

impl Rogue {
    /// Opens the publisher of an applied `flood` or `nan` occurrence on `bus` (the node of the
    /// process that plays it); it publishes on the frames `[o.frame, o.frame + o.span_frames)`.
    pub fn open(bus: &Bus, o: &FaultOccurrence) -> Result<Rogue, RogueError> {
        let (vehicle, per_frame) = checked(o)?;
        let opened = |kind: TopicKind| {
            move |source| RogueError::Open {
                topic: format!("{vehicle}/{kind}"),
                source,
            }
        };
        let port = match per_frame {
            Some(per_frame) => Port::Flood {
                cmd: bus
                    .publisher::<Command>(vehicle, TopicKind::Cmd)
                    .map_err(opened(TopicKind::Cmd))?,
                per_frame,
            },
            None => Port::Nan {
                pose: bus
                    .publisher::<Pose>(vehicle, TopicKind::Pose)
                    .map_err(opened(TopicKind::Pose))?,
            },
        };
        Ok(Rogue {
            port,
            vehicle: vehicle.to_string(),
            from: o.frame,
            until: o.frame.saturating_add(u64::from(o.span_frames)),
            published: 0,
        })
    }

    /// Publishes frame `frame`'s (time `time_s`) rogue samples: a flood's `per_frame` commands
    /// or one NaN pose, stamped with that frame and time; nothing for a frame outside the span.
    pub fn publish_frame(&mut self, frame: u64, time_s: f64) -> Result<(), RogueError> {
        if !(self.from..self.until).contains(&frame) {
            return Ok(());
        }
        let published = &mut self.published;
        match &mut self.port {
            Port::Flood { cmd, per_frame } => {
                let c = Command {
                    frame,
                    time_s,
                    thrust_n: 0.0,
                    body_rate_body_radps: [FLOOD_ROLL_RATE_RADPS, 0.0, 0.0],
                    mode: CommandMode::ThrustBodyRates as u8,
                    ..Command::default()
                };
                for _ in 0..*per_frame {
                    cmd.publish(&c).map_err(|source| RogueError::Publish {
                        topic: cmd.service_name().to_string(),
                        source,
                    })?;
                    *published += 1;
                }
            }
            Port::Nan { pose } => {
                let nan = f64::NAN;
                let p = Pose {
                    frame,
                    time_s,
                    position_ned_m: [nan; 3],
                    attitude_wxyz: [nan; 4],
                    velocity_ned_mps: [nan; 3],
                    acceleration_ned_mps2: [nan; 3],
                    angular_velocity_body_radps: [nan; 3],
                    tracked: 1,
                    rates_valid: 1,
                    ..Pose::default()
                };
                pose.publish(&p).map_err(|source| RogueError::Publish {
                    topic: pose.service_name().to_string(),
                    source,
                })?;
                *published += 1;
            }
        }
        Ok(())
    }

    /// The first frame after its span (the frame its fault's `ended` occurrence is for).
    pub fn ends_at(&self) -> u64 {
        self.until
    }

    /// The first frame it publishes on.
    pub fn starts_at(&self) -> u64 {
        self.from
    }

    /// `flood` or `nan`.
    pub fn action(&self) -> ActionKind {
        match self.port {
            Port::Flood { .. } => ActionKind::Flood,
            Port::Nan { .. } => ActionKind::Nan,
        }
    }

    /// The vehicle whose topic it publishes on.
    pub fn vehicle(&self) -> &str {
        &self.vehicle
    }

    /// The samples it published so far.
    pub fn published(&self) -> u64 {
        self.published
    }
}

#[cfg(test)]
mod tests {
    use super::{RogueError, checked};
    use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};

    fn occurrence(action: ActionKind, target: &str, span: u32, value: f64) -> FaultOccurrence {
        FaultOccurrence {
            frame: 100,
            time_s: 2.0,
            index: None,
            action,
            target: FaultTarget::parse(target).expect("target"),
            phase: Phase::Applied,
            span_frames: span,
            value,
        }
    }

    #[test]
    fn only_a_flood_or_nan_on_a_vehicle_with_a_span_opens() {
        assert_eq!(
            checked(&occurrence(ActionKind::Flood, "f1", 10, 100.0)).ok(),
            Some(("f1", Some(100)))
        );
        assert_eq!(
            checked(&occurrence(ActionKind::Nan, "f1", 10, 0.0)).ok(),
            Some(("f1", None))
        );
        let refused = |o: FaultOccurrence| checked(&o).expect_err("refused").to_string();
        assert_eq!(
            refused(occurrence(ActionKind::Kill, "f1/brain", 0, 0.0)),
            "action \"kill\" is not a rogue publisher's (\"flood\" or \"nan\")"
        );
        assert_eq!(
            refused(occurrence(ActionKind::Nan, "f1/brain", 10, 0.0)),
            "nan: the target must be a vehicle's name, got \"f1/brain\""
        );
        assert_eq!(
            refused(occurrence(ActionKind::Flood, "f1", 0, 10.0)),
            "f1 flood: its span is 0 frames"
        );
        for v in [0.0, 2.5, 10_001.0, f64::NAN] {
            assert!(matches!(
                checked(&occurrence(ActionKind::Flood, "f1", 10, v)),
                Err(RogueError::BadPerFrame { .. })
            ));
        }
    }
}
