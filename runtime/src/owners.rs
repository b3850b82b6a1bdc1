//! One owner per name, as every process applies it: it takes its claim
//! ([`echelon_bus::Claim`]) when it starts, before it opens anything on the bus, and exits with
//! code 3 when another live process holds it ([`RunError::NameHeld`]); it records its bus node
//! in the claim before it creates a publisher; and it says in its log, once per publisher, when
//! a topic it takes from an owner (commands from its brain, poses and the clock from the mocap
//! emulator) has a foreign publisher, and at its end how many samples it ignored (and, for a
//! plant's commands, how many of its owner's it refused as non-finite or stale).

use crate::exit::RunError;
use echelon_bus::{Bus, Claim, ClaimError, Message, Role, Subscriber, claim_holder};

fn claim_error(e: ClaimError) -> RunError {
    if e.is_held() {
        RunError::NameHeld(e)
    } else {
        RunError::failed("taking the claim", e)
    }
}

/// Takes `role` in `swarm`: refused with [`RunError::NameHeld`] (exit 3) and the holder's pid
/// while another live process holds it.
pub fn claim(swarm: &str, role: Role) -> Result<Claim, RunError> {
    Claim::take(swarm, role).map_err(claim_error)
}

/// Writes `bus`'s node into `claim` (before any publisher of the process exists).
pub fn record_node(claim: &mut Claim, bus: &Bus) -> Result<(), RunError> {
    claim.record_node(bus).map_err(claim_error)
}

/// Refuses with [`RunError::NameHeld`] when any of `roles` of `swarm` is held (the launcher,
/// before it starts the processes that will claim them).
pub fn refuse_if_held(swarm: &str, roles: &[Role]) -> Result<(), RunError> {
    for role in roles {
        match claim_holder(swarm, role).map_err(claim_error)? {
            None => {}
            Some(holder) => {
                return Err(RunError::NameHeld(ClaimError::Held {
                    swarm: swarm.to_string(),
                    role: role.clone(),
                    pid: holder.pid,
                }));
            }
        }
    }
    Ok(())
}

/// Says once per publisher that `sub` ignores a foreign one: "plant f1: ignoring commands on
/// "lab/f1/cmd" from pid 4242: only vehicle f1's brain (pid 4100) publishes them". Costs a
/// field check when there is nothing new.
pub fn say_foreign<T: Message>(who: &str, what: &str, sub: &mut Subscriber<T>) {
    while let Some(f) = sub.next_foreign() {
        let owner = sub
            .owner()
            .map_or_else(|| "its owner".to_string(), ToString::to_string);
        let from = f.pid.map_or_else(
            || "a publisher gone since".to_string(),
            |p| format!("pid {p}"),
        );
        let owner_pid = f
            .owner_pid
            .map_or_else(|| "none running".to_string(), |p| format!("pid {p}"));
        crate::say!(
            "{who}: ignoring {what} on {:?} from {from}: only {owner} ({owner_pid}) publishes them",
            sub.service_name()
        );
    }
}

/// At the end: how many samples `sub` ignored and from whom ("plant f1: ignored 2500 commands
/// on "lab/f1/cmd" from foreign publishers: pid 4242 (2500)"); nothing when it ignored none.
pub fn say_foreign_total<T: Message>(who: &str, what: &str, sub: &Subscriber<T>) {
    let total = sub.counters().rejected_foreign;
    if total == 0 {
        return;
    }
    let named: Vec<String> = sub
        .foreign()
        .iter()
        .map(|f| match f.pid {
            Some(p) => format!("pid {p} ({})", f.ignored),
            None => format!("a publisher gone since ({})", f.ignored),
        })
        .collect();
    let from = if named.is_empty() {
        "publishers it could not judge".to_string()
    } else {
        format!("foreign publishers: {}", named.join(", "))
    };
    crate::say!(
        "{who}: ignored {total} {what} on {:?} from {from}",
        sub.service_name()
    );
}

/// At the end: how many samples `sub` refused by its receive checks, by reason ("plant f1:
/// refused 5 commands on "lab/f1/cmd" from its owner: 3 non-finite, 2 with a frame going
/// backwards, 0 from a replaced publisher"); nothing when it refused none. Foreign samples are
/// [`say_foreign_total`]'s.
pub fn say_refused_total<T: Message>(who: &str, what: &str, sub: &Subscriber<T>) {
    let c = sub.counters();
    let total = c.rejected_nonfinite + c.rejected_backwards + c.rejected_superseded;
    if total == 0 {
        return;
    }
    crate::say!(
        "{who}: refused {total} {what} on {:?}: {} non-finite, {} with a frame going backwards, {} from a replaced publisher",
        sub.service_name(),
        c.rejected_nonfinite,
        c.rejected_backwards,
        c.rejected_superseded
    );
}
