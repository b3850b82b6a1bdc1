//! The hand-over flags of `follower-proc` (`--successor`, `--handover-offset`) resolved over the
//! scenario's `successor` and `handover` fields ([`echelon_core::handover`]).

use crate::brain::FollowerArgs;
use crate::exit::RunError;
use echelon_core::generator::FormationOffset;
use echelon_core::handover::{Handover, handover_offset};
use echelon_core::scenario::{Scenario, check_name};

/// Parses "dx,dy" or "dx,dy,dz" (finite numbers).
pub fn parse_offset_2_or_3(s: &str) -> Result<[Option<f64>; 3], String> {
    let v = crate::args::parse_finite_list(s, 2..=3, "dx,dy or dx,dy,dz")?;
    Ok([v.first().copied(), v.get(1).copied(), v.get(2).copied()])
}

impl FollowerArgs {
    /// The hand-over part from `--successor` and `--handover-offset` over the scenario's.
    pub(crate) fn handover(
        &self,
        name: &str,
        leader: &str,
        offset: &FormationOffset,
        scenario: Option<&Scenario>,
        from_scenario: Option<Handover>,
    ) -> Result<Option<Handover>, RunError> {
        let successor = match (&self.successor, &from_scenario) {
            (Some(s), _) => Some(s.clone()),
            (None, Some(Handover::Successor)) => Some(name.to_string()),
            (None, Some(Handover::Rejoin { successor, .. })) => Some(successor.clone()),
            (None, None) => None,
        };
        let Some(successor) = successor else {
            if self.handover_offset.is_some() {
                return Err(RunError::Usage(
                    "--handover-offset needs a successor to follow: give --successor NAME".into(),
                ));
            }
            return Ok(None);
        };
        check_name(&successor).map_err(|m| RunError::Usage(format!("--successor: {m}")))?;
        if successor == leader {
            return Err(RunError::Usage(format!(
                "--successor: {successor:?} is the leader itself; name one of its followers"
            )));
        }
        if successor == name {
            if self.handover_offset.is_some() {
                return Err(RunError::Usage(
                    "--handover-offset: this vehicle is the successor: it leads, it has no offset to follow"
                        .into(),
                ));
            }
            return Ok(Some(Handover::Successor));
        }
        // d - d_S from the scenario, when it knows the successor.
        let derived = scenario
            .and_then(|s| s.vehicle(&successor))
            .and_then(|v| v.offset_m)
            .map(|d| {
                handover_offset(
                    offset,
                    &FormationOffset {
                        dx_m: d[0],
                        dy_m: d[1],
                        dz_m: d[2],
                    },
                )
            });
        let scenario_offset = match (&from_scenario, &self.successor) {
            (
                Some(Handover::Rejoin {
                    successor: s,
                    offset,
                }),
                _,
            ) if *s == successor => Some(*offset),
            _ => derived,
        };
        let offset = match (self.handover_offset, scenario_offset) {
            (Some([Some(dx), Some(dy), dz]), d) => FormationOffset {
                dx_m: dx,
                dy_m: dy,
                dz_m: dz.or(d.map(|d| d.dz_m)).unwrap_or(0.0),
            },
            (_, Some(d)) => d,
            (_, None) => {
                return Err(RunError::Usage(format!(
                    "--successor {successor:?}: give --handover-offset dx,dy[,dz] (no scenario says where {successor:?} flies)"
                )));
            }
        };
        if offset.dx_m == 0.0 {
            return Err(RunError::Usage(
                "--handover-offset: d_x = 0 makes Gamma of eq (15) singular; choose a non-zero d_x"
                    .into(),
            ));
        }
        Ok(Some(Handover::Rejoin { successor, offset }))
    }
}
