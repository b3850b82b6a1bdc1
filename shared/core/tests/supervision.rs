//! The scenario's `[supervision]` table: its defaults, which place a process's policy comes from
//! (its vehicle, then its kind, then `[supervision]`), the back-off's doubling and cap, and each
//! value refused (by which check, at which field).

use echelon_core::scenario::{Scenario, ScenarioErrorKind as K};
use echelon_core::supervision::{PolicyOverride, ProcessKind, Restart, RestartPolicy, Supervision};

fn section_4() -> Scenario {
    Scenario::parse_builtin("section-4").expect("built-in")
}

/// `section-4` with `extra` TOML appended (a `[supervision]` table, ...), parsed.
fn parse_with(extra: &str) -> Result<Scenario, echelon_core::scenario::ScenarioError> {
    let text = echelon_core::scenario::BUILTIN[0].1;
    Scenario::parse(&format!("{text}\n{extra}\n"), None)
}

/// The error of `s`: its kind and field.
fn refused(s: &Scenario) -> (K, String) {
    let e = s.validate().expect_err("refused");
    assert!(e.to_string().contains(&e.field), "{e}");
    (e.kind, e.field)
}

#[test]
fn the_default_policy_is_on_failure_three_restarts_half_a_second_doubling_to_8_s() {
    let s = section_4().validated().expect("valid");
    assert_eq!(s.supervision, Supervision::default());
    let p = s.restart_policy(ProcessKind::Brain, Some("f1"));
    assert_eq!(
        p,
        RestartPolicy {
            restart: Restart::OnFailure,
            max_restarts: 3,
            backoff_s: 0.5,
            max_backoff_s: 8.0,
        }
    );
    assert_eq!(s.supervision.stall_timeout_s, 60.0);
    assert!(p.allows(0) && p.allows(2) && !p.allows(3));
    let backoffs: Vec<f64> = (1..=7).map(|n| p.backoff_before(n)).collect();
    assert_eq!(backoffs, [0.5, 1.0, 2.0, 4.0, 8.0, 8.0, 8.0]);
    assert_eq!(p.backoff_before(u32::MAX), 8.0);
    for kind in [
        ProcessKind::Plant,
        ProcessKind::Mocap,
        ProcessKind::Recorder,
        ProcessKind::Bridge,
    ] {
        assert_eq!(s.restart_policy(kind, None), p, "{kind:?}");
    }
    let never = RestartPolicy {
        restart: Restart::Never,
        ..p
    };
    assert!(!never.allows(0));
}

#[test]
fn each_field_comes_from_the_vehicle_then_its_kind_then_supervision() {
    let s = parse_with(
        r#"
        [supervision]
        max_restarts = 5
        backoff_s = 0.25
        max_backoff_s = 1.0
        stall_timeout_s = 30.0
        [supervision.brain]
        restart = "never"
        [supervision.mocap]
        max_restarts = 1
        backoff_s = 0.0
        "#,
    )
    .expect("parse");
    let mut s = s;
    s.vehicles[1].supervision = Some(PolicyOverride {
        restart: Some(Restart::OnFailure),
        max_restarts: Some(9),
        backoff_s: None,
    });
    let s = s.validated().expect("valid");
    let p = |kind, v| s.restart_policy(kind, v);
    // The brain table makes brains "never"; f1's own table makes its brain and plant
    // on-failure with 9 restarts, its back-off from [supervision].
    assert_eq!(
        p(ProcessKind::Brain, Some("leader")).restart,
        Restart::Never
    );
    assert_eq!(p(ProcessKind::Brain, Some("leader")).max_restarts, 5);
    for kind in [ProcessKind::Brain, ProcessKind::Plant] {
        let f1 = p(kind, Some("f1"));
        assert_eq!(
            (f1.restart, f1.max_restarts, f1.backoff_s, f1.max_backoff_s),
            (Restart::OnFailure, 9, 0.25, 1.0),
            "{kind:?}"
        );
    }
    assert_eq!(
        p(ProcessKind::Plant, Some("f2")).restart,
        Restart::OnFailure
    );
    let m = p(ProcessKind::Mocap, None);
    assert_eq!((m.max_restarts, m.backoff_s), (1, 0.0));
    assert_eq!(m.backoff_before(3), 0.0);
    // A vehicle the scenario does not have takes its kind's policy.
    assert_eq!(
        p(ProcessKind::Brain, Some("nobody")).restart,
        Restart::Never
    );
    // The cap binds the doubling: 0.25, 0.5, 1, 1.
    let f2 = p(ProcessKind::Plant, Some("f2"));
    assert_eq!(
        (1..=4).map(|n| f2.backoff_before(n)).collect::<Vec<_>>(),
        [0.25, 0.5, 1.0, 1.0]
    );
}

#[test]
fn restart_reads_on_failure_and_never_and_prints_on_failure() {
    for (text, want) in [
        ("on_failure", Restart::OnFailure),
        ("on-failure", Restart::OnFailure),
        ("never", Restart::Never),
    ] {
        let s = parse_with(&format!("[supervision]\nrestart = \"{text}\"\n")).expect("parse");
        assert_eq!(s.supervision.restart, want, "{text}");
    }
    assert_eq!(Restart::OnFailure.as_str(), "on_failure");
    assert_eq!(Restart::Never.as_str(), "never");
}

/// `echelon check` prints every default (the kinds' tables and a vehicle's only when set), and
/// what it prints reads back the same.
#[test]
fn the_table_survives_the_toml_round_trip() {
    let plain = section_4().to_toml();
    assert!(plain.contains("[supervision]"), "{plain}");
    for line in [
        "restart = \"on_failure\"",
        "max_restarts = 3",
        "backoff_s = 0.5",
        "max_backoff_s = 8.0",
        "stall_timeout_s = 60.0",
    ] {
        assert!(plain.contains(line), "{line} not in:\n{plain}");
    }
    assert!(!plain.contains("[supervision.brain]"), "{plain}");
    let mut s = parse_with("[supervision.recorder]\nrestart = \"never\"\n").expect("parse");
    s.vehicles[2].supervision = Some(PolicyOverride {
        backoff_s: Some(2.0),
        ..PolicyOverride::default()
    });
    let text = s.to_toml();
    assert!(text.contains("[supervision.recorder]"), "{text}");
    let back = Scenario::parse(&text, None).expect("parse back");
    assert_eq!(back, s);
    back.validate().expect("valid");
}

#[test]
fn an_unknown_field_or_kind_is_refused_as_unknown() {
    for extra in [
        "[supervision]\nrestarts = 3\n",
        "[supervision.leader]\nrestart = \"never\"\n",
        "[supervision.brain]\nstall_timeout_s = 5.0\n",
    ] {
        let e = parse_with(extra).expect_err(extra);
        assert_eq!(e.kind, K::UnknownField, "{extra}: {e}");
        assert!(e.message.starts_with("line "), "{e}");
    }
    let text = echelon_core::scenario::BUILTIN[0].1.replacen(
        "name = \"f1\"",
        "name = \"f1\"\nsupervision = { retries = 1 }",
        1,
    );
    let e = Scenario::parse(&text, None).expect_err("unknown vehicle field");
    assert_eq!(e.kind, K::UnknownField, "{e}");
}

#[test]
fn a_bad_restart_value_or_a_negative_count_is_a_parse_error() {
    for extra in [
        "[supervision]\nrestart = \"always\"\n",
        "[supervision]\nrestart = 1\n",
        "[supervision]\nmax_restarts = -1\n",
        "[supervision]\nmax_restarts = 1.5\n",
        "[supervision.plant]\nmax_restarts = \"3\"\n",
    ] {
        let e = parse_with(extra).expect_err(extra);
        assert_eq!(e.kind, K::Parse, "{extra}: {e}");
        assert!(e.message.starts_with("line "), "{e}");
    }
}

#[test]
fn a_negative_or_non_finite_backoff_is_refused_where_it_is_set() {
    let mut s = section_4();
    s.supervision.backoff_s = -0.1;
    assert_eq!(refused(&s), (K::OutOfRange, "supervision.backoff_s".into()));
    s.supervision.backoff_s = f64::NAN;
    assert_eq!(refused(&s), (K::NonFinite, "supervision.backoff_s".into()));
    let mut s = section_4();
    s.supervision.plant = Some(PolicyOverride {
        backoff_s: Some(-1.0),
        ..PolicyOverride::default()
    });
    assert_eq!(
        refused(&s),
        (K::OutOfRange, "supervision.plant.backoff_s".into())
    );
    let mut s = section_4();
    s.vehicles[1].supervision = Some(PolicyOverride {
        backoff_s: Some(f64::INFINITY),
        ..PolicyOverride::default()
    });
    assert_eq!(
        refused(&s),
        (K::NonFinite, "vehicles[1].supervision.backoff_s".into())
    );
    // Zero is allowed: restart at once.
    let mut s = section_4();
    s.supervision.backoff_s = 0.0;
    s.validate().expect("valid");
}

#[test]
fn a_negative_backoff_cap_is_refused() {
    let mut s = section_4();
    s.supervision.max_backoff_s = -1.0;
    assert_eq!(
        refused(&s),
        (K::OutOfRange, "supervision.max_backoff_s".into())
    );
    // A cap below the back-off caps it.
    s.supervision.max_backoff_s = 0.1;
    let p = s
        .validated()
        .expect("valid")
        .restart_policy(ProcessKind::Brain, None);
    assert_eq!(p.backoff_before(1), 0.1);
}

#[test]
fn a_stall_timeout_under_a_second_is_refused() {
    let mut s = section_4();
    s.supervision.stall_timeout_s = 0.5;
    let e = s.validate().expect_err("refused");
    assert_eq!(
        (e.kind, e.field.as_str()),
        (K::OutOfRange, "supervision.stall_timeout_s")
    );
    assert!(e.message.contains(">= 1"), "{e}");
    s.supervision.stall_timeout_s = f64::INFINITY;
    assert_eq!(
        refused(&s),
        (K::NonFinite, "supervision.stall_timeout_s".into())
    );
    s.supervision.stall_timeout_s = 1.0;
    s.validate().expect("valid");
}
