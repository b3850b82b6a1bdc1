//! Scenario validation and the hand-over fields: what `successor` and `handover` mean once
//! validated, and which values are refused (by which check, at which field).

use echelon_core::brain::Role;
use echelon_core::generator::FormationOffset;
use echelon_core::handover::Handover;
use echelon_core::scenario::{
    BUILTIN, ExternalVehicle, HandoverOffsetConfig, HostConfig, Scenario, ScenarioErrorKind as K,
    VehicleConfig,
};

fn section_4() -> Scenario {
    Scenario::parse_builtin("section-4").expect("built-in")
}

fn section_4_with_successor() -> Scenario {
    let mut s = section_4();
    s.vehicles[0].successor = Some("f1".into());
    s
}

/// The error of `s`: its kind and field.
fn refused(s: &Scenario) -> (K, String) {
    let e = s.validate().expect_err("refused");
    (e.kind, e.field)
}

#[test]
fn a_successor_and_its_siblings_hand_over_offsets() {
    let s = section_4_with_successor();
    s.validate().expect("valid");
    assert_eq!(s.handover_of("f1"), Some(Handover::Successor));
    match s.handover_of("f2") {
        Some(Handover::Rejoin { successor, offset }) => {
            assert_eq!(successor, "f1");
            // Siblings side by side: f2 keeps d_x and drops back behind f1.
            assert_eq!((offset.dx_m, offset.dy_m, offset.dz_m), (0.35, -0.7, 0.0));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(s.handover_of("leader"), None);
    // It survives the TOML round trip (recordings and --dump carry it).
    let back = Scenario::parse(&s.to_toml(), None).expect("parse");
    assert_eq!(back, s);
    let mut e = s.clone();
    e.vehicles[2].handover = Some(HandoverOffsetConfig {
        d_x: 0.4,
        d_y: -0.8,
        d_z: None,
    });
    e.validate().expect("valid");
    match e.handover_of("f2") {
        Some(Handover::Rejoin { offset, .. }) => {
            assert_eq!((offset.dx_m, offset.dy_m, offset.dz_m), (0.4, -0.8, 0.0));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn bad_hand_over_fields_are_refused_by_kind_and_field() {
    let mut s = section_4_with_successor();
    s.vehicles[0].successor = Some("f9".into());
    assert_eq!(
        refused(&s),
        (K::BadSuccessor, "vehicles[0].successor".into())
    );

    let mut s = section_4();
    s.vehicles[1].successor = Some("f2".into());
    assert_eq!(
        refused(&s),
        (K::BadSuccessor, "vehicles[1].successor".into())
    );

    let mut s = section_4_with_successor();
    s.vehicles[2].handover = Some(HandoverOffsetConfig {
        d_x: 0.0,
        d_y: -0.7,
        d_z: None,
    });
    assert_eq!(
        refused(&s),
        (K::SingularOffset, "vehicles[2].handover.d_x".into())
    );

    // A hand-over offset where there is no successor to follow, or on the successor itself.
    let mut s = section_4();
    s.vehicles[2].handover = Some(HandoverOffsetConfig {
        d_x: 0.35,
        d_y: -0.7,
        d_z: None,
    });
    assert_eq!(refused(&s), (K::BadHandover, "vehicles[2].handover".into()));
    let mut s = section_4_with_successor();
    s.vehicles[1].handover = Some(HandoverOffsetConfig {
        d_x: 0.35,
        d_y: -0.7,
        d_z: None,
    });
    assert_eq!(refused(&s), (K::BadHandover, "vehicles[1].handover".into()));

    // Lemma 2 against the lost leader's path: |d_x κ| ≥ 1.
    let mut s = section_4_with_successor();
    s.vehicles[2].handover = Some(HandoverOffsetConfig {
        d_x: 50.0,
        d_y: -0.7,
        d_z: None,
    });
    let e = s.validate().unwrap_err();
    assert_eq!(
        (e.kind, e.field.as_str()),
        (K::CurvatureBound, "vehicles[2].handover.d_x")
    );
}

#[test]
fn every_check_has_its_kind() {
    type Case = (fn(&mut Scenario), K, &'static str);
    let cases: Vec<Case> = vec![
        (|s| s.name = "a b".into(), K::BadName, "name"),
        (
            |s| s.vehicles[2].name = "f1".into(),
            K::DuplicateName,
            "vehicles[2].name",
        ),
        (|s| s.vehicles.clear(), K::NoVehicles, "vehicles"),
        (
            |s| s.vehicles[1].leader = Some("x".into()),
            K::UnknownLeader,
            "vehicles[1].leader",
        ),
        (
            |s| s.vehicles[1].leader = Some("f1".into()),
            K::Cycle,
            "vehicles[1].leader",
        ),
        (
            |s| {
                s.vehicles[1].leader = Some("f2".into());
                s.vehicles[2].leader = Some("f1".into());
            },
            K::Cycle,
            "vehicles[1].leader",
        ),
        (
            |s| s.vehicles[1].offset_m = Some([0.0, 0.3, 0.0]),
            K::SingularOffset,
            "vehicles[1].offset_m[0]",
        ),
        (
            |s| s.vehicles[1].offset_m = Some([f64::NAN, 0.3, 0.0]),
            K::NonFinite,
            "vehicles[1].offset_m[0]",
        ),
        (
            |s| s.vehicles[1].offset_m = None,
            K::MissingField,
            "vehicles[1].offset_m",
        ),
        (
            |s| s.vehicles[0].leader = Some("f1".into()),
            K::BadRole,
            "vehicles[0].leader",
        ),
        (|s| s.duration_s = 0.0, K::NonPositive, "duration_s"),
        (
            |s| s.formation.trigger_e_max_m = -1.0,
            K::NonPositive,
            "formation.trigger_e_max_m",
        ),
        (
            |s| s.formation.path_resume_max_m = 0.0,
            K::NonPositive,
            "formation.path_resume_max_m",
        ),
        (
            |s| s.formation.recovered_within_m = 0.0,
            K::NonPositive,
            "formation.recovered_within_m",
        ),
        (|s| s.mocap.rate_hz = 0.0, K::OutOfRange, "mocap.rate_hz"),
        (
            |s| s.mocap.dropout_probability = 1.0,
            K::OutOfRange,
            "mocap.dropout_probability",
        ),
        (
            |s| s.mocap.model = s.mocap.model.noiseless().with_position_sigma(f64::NAN),
            K::NonFinite,
            "mocap.model.position_sigma_m",
        ),
        (
            |s| s.mocap.model = s.mocap.model.noiseless().with_position_sigma(-0.1),
            K::OutOfRange,
            "mocap.model.position_sigma_m",
        ),
        (
            |s| s.plant_rate_hz = 1010.0,
            K::RateMismatch,
            "plant_rate_hz",
        ),
        (
            |s| s.vehicles[1].initial_position_m[2] = 1.0,
            K::UnderFloor,
            "vehicles[1].initial_position_m[2]",
        ),
        (
            |s| s.vehicles[1].initial_position_m = s.vehicles[0].initial_position_m,
            K::TooClose,
            "vehicles[0].initial_position_m",
        ),
        (
            |s| s.vehicles[1].offset_m = Some([50.0, 0.3, 0.0]),
            K::CurvatureBound,
            "vehicles[1].offset_m[0]",
        ),
        (
            |s| s.defaults.failsafe.command_timeout_s = 0.0,
            K::NonPositive,
            "defaults.failsafe.command_timeout_s",
        ),
    ];
    for (i, (edit, kind, field)) in cases.into_iter().enumerate() {
        let mut s = section_4();
        edit(&mut s);
        let e = s.validate().expect_err("refused");
        assert_eq!((e.kind, e.field.as_str()), (kind, field), "case {i}: {e}");
        assert!(e.to_string().contains(field), "case {i}: {e}");
    }
    let e = Scenario::parse("name = \"x\"\nvehicles = []\nbogus = 1\n", None).unwrap_err();
    assert_eq!(e.kind, K::UnknownField, "{e}");
    assert!(e.message.contains("line 3"), "{e}");
    let e = Scenario::parse("vehicles = []\n", None).unwrap_err();
    assert_eq!(e.kind, K::MissingField, "{e}");
    assert_eq!(
        Scenario::load_or_builtin("no-such-scenario")
            .unwrap_err()
            .kind,
        K::NoSuchScenario
    );
}

#[test]
fn every_built_in_scenario_is_valid() {
    for (name, _) in BUILTIN {
        let valid = Scenario::builtin(name).expect("valid");
        assert_eq!(valid.name, *name);
        for v in &valid.vehicles {
            let brain = valid.brain_config(&v.name).expect("a brain");
            assert_eq!(brain.name, v.name);
            let plant = valid.plant_config(&v.name).expect("a plant");
            assert_eq!(plant.plant_rate_hz, valid.plant_rate_hz);
        }
        assert!(valid.brain_config("no-such-vehicle").is_none());
        assert_eq!(valid.mocap_config(), valid.mocap);
    }
}

#[test]
fn an_invalid_edit_of_a_valid_scenario_is_refused_with_its_kind() {
    let valid = Scenario::builtin("section-4").expect("valid");
    let e = valid
        .clone()
        .edit(|s| s.vehicles[2].offset_m = Some([0.0, -0.35, -0.3]))
        .unwrap_err();
    assert_eq!(
        (e.kind, e.field.as_str()),
        (K::SingularOffset, "vehicles[2].offset_m[0]")
    );
    // Blamed on a flag, the message names the flag instead of the field.
    let e = e.with_flag("--offset");
    assert!(e.field_is_in("vehicles[2]") && !e.field_is_in("vehicles[2].off"));
    assert_eq!(
        e.to_string(),
        "--offset: d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x"
    );
    let seeded = valid.edit(|s| s.seed = 7).expect("still valid");
    assert_eq!(seeded.seed, 7);
}

#[test]
fn a_one_vehicle_scenario_equals_the_same_vehicle_in_a_file() {
    // What follower-proc --vehicle f --leader lead --offset 0.3,0.3,-0.2 makes without a
    // scenario: one vehicle, its leader known by name only.
    let f = VehicleConfig {
        leader: Some("lead".into()),
        offset_m: Some([0.3, 0.3, -0.2]),
        ..VehicleConfig::new("f", [0.0; 3])
    };
    let mut flags = Scenario::with_vehicles("f", vec![f]);
    flags.external.push(ExternalVehicle {
        name: "lead".into(),
        successor: None,
        offset_m: None,
    });
    let flags = flags.validated().expect("valid");
    let text = r#"
        name = "f"
        [[vehicles]]
        name = "f"
        leader = "lead"
        offset_m = [0.3, 0.3, -0.2]
        initial_position_m = [0.0, 0.0, 0.0]
        [[external]]
        name = "lead"
    "#;
    let file = Scenario::parse(text, None)
        .expect("parse")
        .validated()
        .expect("valid");
    assert_eq!(flags, file);
    let brain = flags.brain_config("f").expect("a brain");
    assert_eq!(brain, file.brain_config("f").expect("a brain"));
    match brain.role {
        Role::Follower { leader, offset, .. } => {
            assert_eq!(leader, "lead");
            assert_eq!(offset, FormationOffset::from([0.3, 0.3, -0.2]));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(flags.plant_config("f"), file.plant_config("f"));
    // An external vehicle's successor unknown offset needs an explicit hand-over offset.
    let mut s = flags.into_scenario();
    s.external[0].successor = Some("s".into());
    s.external.push(ExternalVehicle {
        name: "s".into(),
        successor: None,
        offset_m: None,
    });
    assert_eq!(refused(&s), (K::BadHandover, "vehicles[0].handover".into()));
    s.vehicles[0].handover = Some(HandoverOffsetConfig {
        d_x: 0.3,
        d_y: -0.6,
        d_z: None,
    });
    let s = s.validated().expect("valid");
    assert_eq!(
        s.handover_of("f"),
        Some(Handover::Rejoin {
            successor: "s".into(),
            offset: FormationOffset::from([0.3, -0.6, 0.0]),
        })
    );
}

/// A refusal that reports another check's error carries it as `source()`, typed: a path's,
/// the hold limits', the parser's, the file system's.
#[test]
fn errors_chain_to_the_check_that_refused() {
    use std::error::Error;
    let mut s = section_4();
    s.formation.hold.max_jerk_mps3 = -1.0;
    let e = s.validate().expect_err("refused");
    assert_eq!(e.kind, K::BadHold);
    let hold = e
        .source()
        .and_then(|c| c.downcast_ref::<echelon_core::hold::HoldLimitsError>())
        .expect("the hold limits' own error as source()");
    assert_eq!((hold.field, hold.value), ("max_jerk_mps3", -1.0));

    let e = Scenario::parse("name = \"x\"\nnope = 1\n", None).expect_err("unknown field");
    assert_eq!(e.kind, K::UnknownField);
    assert!(
        e.source()
            .is_some_and(|c| c.downcast_ref::<toml::de::Error>().is_some()),
        "{e}: the parser's error as source()"
    );

    let e = Scenario::read(std::path::Path::new("/nonexistent/echelon.toml")).expect_err("read");
    assert_eq!(e.kind, K::Read);
    let io = e
        .source()
        .and_then(|c| c.downcast_ref::<std::io::Error>())
        .expect("the io error as source()");
    assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
    assert!(
        e.to_string().starts_with("/nonexistent/echelon.toml: "),
        "{e}"
    );
}

/// A vehicle with neither a path nor a leader is refused (both is `BadRole` above too).
#[test]
fn a_vehicle_with_neither_path_nor_leader_is_refused() {
    let mut s = section_4();
    s.vehicles[1].leader = None;
    s.vehicles[1].offset_m = None;
    let (kind, field) = refused(&s);
    assert_eq!(kind, K::BadRole);
    assert!(field.starts_with("vehicles[1]"), "{field}");
}

/// The no-inversion bound (31) is a warning, not an error: section-4's lemniscate has maximum
/// curvature 2 1/m, so for d_x = 0.35 m, arcsin|d_x κ_L| = 0.775 rad; with d_y = 0.35 m,
/// atan2(d_x, |d_y|) = 0.785 rad holds it, with d_y = 0.40 m (0.719 rad) it fails.
#[test]
fn the_no_inversion_bound_31_is_a_warning_naming_the_vehicle() {
    let held = section_4().validated().expect("valid");
    assert!(held.warnings().is_empty(), "{:?}", held.warnings());
    let mut s = section_4();
    s.vehicles[1].offset_m = Some([0.35, 0.40, -0.3]);
    let v = s.validated().expect("a warning, not an error");
    assert_eq!(v.warnings().len(), 1, "{:?}", v.warnings());
    let w = &v.warnings()[0];
    assert!(
        w.starts_with("vehicles[1] (f1): ") && w.contains("(31)"),
        "{w}"
    );
}

/// An external brain's command (`brain_command`): parsed from TOML and kept through the
/// scenario's TOML text (the copy a launcher gives its processes); an empty list, an empty
/// program and a NUL byte are refused at the field, with the message naming what is wrong.
#[test]
fn an_external_brain_command_is_kept_and_its_errors_are_named() {
    let text = r#"
        name = "py"
        [[vehicles]]
        name = "leader"
        initial_position_m = [0.0, 0.0, 0.0]
        path = { kind = "hover", position_m = [0.0, 0.0, -1.0] }
        [[vehicles]]
        name = "p1"
        leader = "leader"
        offset_m = [0.5, 1.0, 0.0]
        initial_position_m = [1.0, -1.0, 0.0]
        brain_command = ["python3", "examples/python_follower.py"]
    "#;
    let s = Scenario::parse(text, None).expect("parses");
    s.validate().expect("valid");
    let cmd = Some(vec![
        "python3".to_string(),
        "examples/python_follower.py".to_string(),
    ]);
    assert_eq!(s.vehicles[1].brain_command, cmd);
    assert_eq!(s.vehicles[0].brain_command, None);
    let again = Scenario::parse(&s.to_toml(), None).expect("its own TOML parses");
    assert_eq!(again.vehicles[1].brain_command, cmd);
    let cases: [(Vec<&str>, &str, &str); 4] = [
        (vec![], "vehicles[1].brain_command", "needs a program"),
        (vec![""], "vehicles[1].brain_command[0]", "is empty"),
        (
            vec!["  ", "x.py"],
            "vehicles[1].brain_command[0]",
            "is empty",
        ),
        (
            vec!["python3", "a\0b"],
            "vehicles[1].brain_command[1]",
            "NUL",
        ),
    ];
    for (cmd, field, says) in cases {
        let mut bad = s.clone();
        bad.vehicles[1].brain_command = Some(cmd.iter().map(|a| a.to_string()).collect());
        let e = bad.validate().expect_err("refused");
        assert_eq!(
            (e.kind, e.field.as_str()),
            (K::BadCommand, field),
            "{cmd:?}: {e}"
        );
        assert!(e.message.contains(says), "{cmd:?}: {e}");
    }
    // As `echelon run` reports it: the file, the field and what is wrong.
    let e = Scenario::parse(
        &text.replace("\"python3\", \"examples/python_follower.py\"", ""),
        None,
    )
    .expect("parses")
    .validate()
    .expect_err("refused")
    .in_file("py.toml");
    assert_eq!(
        e.to_string(),
        "py.toml: vehicles[1].brain_command: an external brain's command needs a program: \
         [\"python3\", \"brain.py\"], not []"
    );
}

fn host(name: &str, endpoint: &str) -> HostConfig {
    HostConfig {
        name: name.into(),
        endpoint: endpoint.into(),
        listen: None,
    }
}

#[test]
fn hosts_place_vehicles_and_the_mocap() {
    let mut s = section_4();
    assert_eq!(s.mocap_host(), None);
    assert_eq!(s.host_of(&s.vehicles[1]), None);
    s.hosts = vec![
        host("a", "tcp/10.0.0.1:7447"),
        HostConfig {
            listen: Some("tcp/0.0.0.0:7447".into()),
            ..host("b", "tcp/10.0.0.2:7447")
        },
    ];
    s.vehicles[1].host = Some("b".into());
    s.validate().expect("valid");
    assert_eq!(s.mocap_host(), Some("a"));
    assert_eq!(s.host_of(&s.vehicles[0]), Some("a"));
    assert_eq!(s.host_of(&s.vehicles[1]), Some("b"));
    let b = s.host("b").expect("b");
    assert_eq!(b.listen_endpoint(), "tcp/0.0.0.0:7447");
    assert_eq!(
        s.host("a").expect("a").listen_endpoint(),
        "tcp/10.0.0.1:7447"
    );
    // It survives the TOML round trip (the run folder's copy carries it to every process).
    let back = Scenario::parse(&s.to_toml(), None).expect("parse");
    assert_eq!(back, s);
}

#[test]
fn bad_hosts_are_refused_by_kind_and_field() {
    let mut s = section_4();
    s.vehicles[2].host = Some("b".into());
    let e = s.validate().expect_err("no hosts");
    assert_eq!(
        (e.kind, e.field.as_str()),
        (K::UnknownHost, "vehicles[2].host")
    );
    assert!(e.to_string().contains("no [[hosts]]"), "{e}");

    s.hosts = vec![host("a", "tcp/10.0.0.1:7447")];
    let e = s.validate().expect_err("unknown host");
    assert_eq!(
        (e.kind, e.field.as_str()),
        (K::UnknownHost, "vehicles[2].host")
    );
    assert!(e.to_string().contains("(a)"), "{e}");

    let mut s = section_4();
    s.hosts = vec![
        host("a", "tcp/10.0.0.1:7447"),
        host("a", "tcp/10.0.0.2:7447"),
    ];
    assert_eq!(refused(&s), (K::DuplicateName, "hosts[1].name".into()));
    s.hosts = vec![host("a.b", "tcp/10.0.0.1:7447")];
    assert_eq!(refused(&s), (K::BadName, "hosts[0].name".into()));
    for bad in [
        "10.0.0.1:7447",
        "udp/10.0.0.1:7447",
        "tcp/10.0.0.1",
        "tcp/:7447",
        "tcp/h:port",
    ] {
        s.hosts = vec![host("a", bad)];
        let e = s.validate().expect_err(bad);
        assert_eq!(
            (e.kind, e.field.as_str()),
            (K::BadEndpoint, "hosts[0].endpoint"),
            "{bad}"
        );
        assert!(e.to_string().contains(bad), "{e}");
    }
    s.hosts = vec![HostConfig {
        listen: Some("tcp/0.0.0.0".into()),
        ..host("a", "tcp/[::1]:7447")
    }];
    assert_eq!(refused(&s), (K::BadEndpoint, "hosts[0].listen".into()));
}
