//! Fault schedules in scenarios: what a valid `[[faults]]` entry becomes, which entries are
//! refused (by which check, at which field, saying what), and how ranges are drawn.

use echelon_core::faults::{ActionKind, Drawn, DrawnTarget, FaultTarget, FaultTime, Trigger};
use echelon_core::scenario::{Scenario, ScenarioErrorKind as K};

/// section-4 (60 s, vehicles leader, f1, f2) with `faults` (TOML `[[faults]]` tables) appended.
fn with_faults(faults: &str) -> Result<Scenario, echelon_core::scenario::ScenarioError> {
    let base = Scenario::parse_builtin("section-4")
        .expect("built-in")
        .to_toml();
    Scenario::parse(&format!("{base}\n{faults}"), None)
}

/// The error of a scenario with `faults`: kind, field and message.
fn refused(faults: &str) -> (K, String, String) {
    let e = match with_faults(faults) {
        Ok(s) => s.validate().expect_err("refused"),
        Err(e) => e,
    };
    (e.kind, e.field.clone(), e.to_string())
}

#[test]
fn the_built_in_schedule_is_valid_and_reads_as_written() {
    let s = Scenario::builtin("section-4-faults").expect("valid");
    let f = s.faults();
    assert_eq!(f.len(), 4);
    assert_eq!(f[0].target, FaultTarget::Brain("f1".into()));
    assert_eq!(f[0].action, ActionKind::Kill);
    assert_eq!(f[0].restart_after_s, Some(2.0));
    assert_eq!(
        f[0].when,
        FaultTime::After {
            trigger: Trigger::Formation,
            delay_s: 5.0
        }
    );
    assert_eq!(f[1].target, FaultTarget::Vehicle("leader".into()));
    assert_eq!(
        (f[1].action, f[1].for_s),
        (ActionKind::Untracked, Some(0.5))
    );
    assert_eq!(f[1].when, FaultTime::At { time_s: 55.0 });
    // 0.5 s at 50 Hz is 25 frames.
    assert_eq!(f[1].span_frames(50.0), 25);
    assert_eq!(
        (f[2].action, f[2].target.to_string()),
        (ActionKind::Freeze, "f2/plant".into())
    );
    assert_eq!((f[3].action, f[3].per_frame), (ActionKind::Flood, 100));
    // The TOML round trip keeps it (the run's folder and recordings carry the scenario).
    let back = Scenario::parse(&s.to_toml(), None).expect("parse");
    assert_eq!(&back, s.scenario());
}

#[test]
fn every_bad_entry_is_refused_by_kind_at_its_field() {
    let cases: &[(&str, K, &str, &str)] = &[
        // (entry, kind, field, part of the message)
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f9/brain\"\naction = \"kill\"",
            K::UnknownTarget,
            "faults[0].target",
            "\"f9\"",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1/motor\"\naction = \"kill\"",
            K::BadFault,
            "faults[0].target",
            "\"motor\"",
        ),
        (
            "[[faults]]\nat_s = 60.0\ntarget = \"f1/brain\"\naction = \"kill\"",
            K::PastEnd,
            "faults[0].at_s",
            "duration_s = 60",
        ),
        (
            "[[faults]]\nat_s = 50.0\ntarget = \"f1/brain\"\naction = \"kill\"\nrestart_after_s = 15.0",
            K::PastEnd,
            "faults[0].restart_after_s",
            "65 s",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1/brain\"\naction = \"freeze\"\nfor_s = 1.0\nrestart_after_s = 2.0",
            K::BadFault,
            "faults[0].restart_after_s",
            "kills nothing",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1/brain\"\naction = \"freeze\"",
            K::MissingField,
            "faults[0].for_s",
            "needs for_s",
        ),
        (
            "[[faults]]\ntarget = \"f1/brain\"\naction = \"kill\"",
            K::MissingField,
            "faults[0].at_s",
            "at_s",
        ),
        (
            "[[faults]]\nat_s = 10.0\nafter = \"formation\"\ntarget = \"f1/brain\"\naction = \"kill\"",
            K::BadFault,
            "faults[0].at_s",
            "not both",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1\"\naction = \"kill\"",
            K::BadFault,
            "faults[0].target",
            "needs a process",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1/brain\"\naction = \"untracked\"\nfor_s = 1.0",
            K::BadFault,
            "faults[0].target",
            "vehicle's name",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1\"\naction = \"noise\"\nfor_s = 1.0",
            K::MissingField,
            "faults[0].sigma_m",
            "sigma_m",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1\"\naction = \"latency\"\nfor_s = 1.0\nlatency_s = 0.03",
            K::BadFault,
            "faults[0].latency_s",
            "whole number of frames",
        ),
        (
            "[[faults]]\nat_s = { uniform = [20.0, 10.0] }\ntarget = \"f1/brain\"\naction = \"kill\"",
            K::BadFault,
            "faults[0].at_s",
            "a <= b",
        ),
        (
            "[[faults]]\nat_s = { uniform = [10.0, 70.0] }\ntarget = \"f1/brain\"\naction = \"kill\"",
            K::PastEnd,
            "faults[0].at_s",
            "70",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = { one_of = [] }\naction = \"kill\"",
            K::BadFault,
            "faults[0].target",
            "no target",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1\"\naction = \"flood\"\nfor_s = 1.0\nper_frame = 0",
            K::OutOfRange,
            "faults[0].per_frame",
            "1 to 10000",
        ),
        (
            "[[faults]]\nat_s = -1.0\ntarget = \"f1/brain\"\naction = \"kill\"",
            K::OutOfRange,
            "faults[0].at_s",
            ">= 0",
        ),
        (
            "[[faults]]\nat_s = 10.0\ntarget = \"f1/brain\"\naction = \"term\"\nrestart_after_s = 0.0",
            K::NonPositive,
            "faults[0].restart_after_s",
            "> 0",
        ),
    ];
    for (entry, kind, field, says) in cases {
        let (k, f, message) = refused(entry);
        assert_eq!((k, f.as_str()), (*kind, *field), "{entry}: {message}");
        assert!(
            message.contains(says),
            "{entry}: {message:?} should say {says:?}"
        );
        assert!(
            message.contains(field),
            "{entry}: {message:?} names no field"
        );
    }
    // The second entry's error names index 1.
    let (_, f, _) = refused(
        "[[faults]]\nat_s = 10.0\ntarget = \"f1/brain\"\naction = \"kill\"\n\n[[faults]]\nat_s = 10.0\ntarget = \"nobody/plant\"\naction = \"kill\"",
    );
    assert_eq!(f, "faults[1].target");
}

#[test]
fn unknown_fields_and_actions_are_parse_errors_naming_them() {
    let e =
        with_faults("[[faults]]\nat_s = 10.0\ntarget = \"f1/brain\"\naction = \"kill\"\nwhen = 3")
            .expect_err("unknown field");
    assert_eq!(e.kind, K::UnknownField, "{e}");
    assert!(e.to_string().contains("when"), "{e}");
    let e = with_faults("[[faults]]\nat_s = 10.0\ntarget = \"f1/brain\"\naction = \"explode\"")
        .expect_err("unknown action");
    assert!(e.to_string().contains("explode"), "{e}");
}

#[test]
fn ranges_are_drawn_per_seed_within_their_ends_and_stay_put_once_drawn() {
    let entry = "[[faults]]\nat_s = { uniform = [15.0, 45.0] }\ntarget = { one_of = [\"f1/brain\", \"f2/brain\"] }\naction = \"kill\"\nrestart_after_s = { uniform = [1.0, 3.0] }";
    let s = with_faults(entry).expect("parse");
    s.validate().expect("valid as ranges");
    assert!(s.faults_have_ranges());
    let mut seen_targets = std::collections::BTreeSet::new();
    let mut times = Vec::new();
    for seed in 0..40 {
        let mut d = s.clone();
        d.draw_faults(seed);
        assert!(!d.faults_have_ranges());
        let f = &d.faults[0];
        let Some(Drawn::Value(at)) = f.at_s else {
            panic!("not drawn: {f:?}")
        };
        assert!((15.0..=45.0).contains(&at), "{at}");
        let Some(Drawn::Value(r)) = f.restart_after_s else {
            panic!("not drawn: {f:?}")
        };
        assert!((1.0..=3.0).contains(&r), "{r}");
        let DrawnTarget::Value(t) = &f.target else {
            panic!("not drawn: {f:?}")
        };
        seen_targets.insert(t.clone());
        times.push(at);
        // The same seed draws the same values; drawing again changes nothing.
        let mut again = s.clone();
        again.draw_faults(seed);
        assert_eq!(again, d);
        let mut twice = d.clone();
        twice.draw_faults(seed + 1);
        assert_eq!(twice, d);
        d.validate().expect("drawn scenario valid");
    }
    assert_eq!(seen_targets.len(), 2, "both targets drawn over 40 seeds");
    times.sort_by(f64::total_cmp);
    times.dedup();
    assert!(
        times.len() > 30,
        "40 seeds drew only {} distinct times",
        times.len()
    );
}
