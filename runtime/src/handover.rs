//! The hand-over flags of `follower-proc` (`--successor`, `--handover-offset`) written into the
//! scenario's `successor` and `handover` fields ([`echelon_core::handover`]); validation then
//! refuses what cannot be flown, naming the flag.

use crate::args::FlagScenario;
use crate::exit::RunError;
use echelon_core::scenario::HandoverOffsetConfig;

/// Writes `--successor` (`successor`: the follower's leader's successor) and
/// `--handover-offset` (`offset`, as parsed by [`crate::args::parse_offset_2_or_3`]) into the
/// fields of vehicle `i`, a follower, and of its leader. A successor the scenario does not
/// know becomes an external vehicle.
pub fn apply_flags(
    fs: &mut FlagScenario,
    i: usize,
    successor: Option<&str>,
    offset: Option<[Option<f64>; 3]>,
) -> Result<(), RunError> {
    let at_handover = format!("vehicles[{i}].handover");
    if let Some(s) = successor {
        let Some(leader) = fs.scenario().vehicles[i].leader.clone() else {
            return Err(RunError::Usage(
                "--successor: this vehicle has no leader to succeed".into(),
            ));
        };
        // A leader the scenario does not know is refused by validation (UnknownLeader).
        let fields: Vec<String> = fs.successor_field(&leader).into_iter().collect();
        fs.know(s, "--successor");
        let s = s.to_string();
        fs.set("--successor", &fields, |sc| {
            let named = |n: &str| n == leader;
            if let Some(v) = sc.vehicles.iter_mut().find(|v| named(&v.name)) {
                v.successor = Some(s);
            } else if let Some(v) = sc.external.iter_mut().find(|v| named(&v.name)) {
                v.successor = Some(s);
            }
        });
        if offset.is_none() {
            fs.blame(
                "--successor (without --handover-offset)",
                std::slice::from_ref(&at_handover),
            );
        }
    }
    if let Some(d) = offset {
        let [Some(d_x), Some(d_y), d_z] = d else {
            return Err(RunError::Usage(
                "--handover-offset: expected dx,dy or dx,dy,dz".into(),
            ));
        };
        let flag = if successor.is_some() {
            "--handover-offset"
        } else {
            "--handover-offset (without --successor)"
        };
        fs.set(flag, &[at_handover], |sc| {
            sc.vehicles[i].handover = Some(HandoverOffsetConfig { d_x, d_y, d_z });
        });
    }
    Ok(())
}
