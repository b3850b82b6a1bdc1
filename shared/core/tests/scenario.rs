//! Scenario validation and the hand-over fields: what `successor` and `handover` mean once
//! validated, and which values are refused (naming the field and the value).

use echelon_core::handover::Handover;
use echelon_core::scenario::{HandoverOffsetConfig, Scenario};

fn section_4_with_successor() -> Scenario {
    let mut s = Scenario::builtin("section-4").expect("built-in");
    s.vehicles[0].successor = Some("f1".into());
    s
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
fn bad_hand_over_fields_name_the_field_and_the_value() {
    let mut s = section_4_with_successor();
    s.vehicles[0].successor = Some("f9".into());
    let e = s.validate().unwrap_err();
    assert_eq!(e.field, "vehicles[0].successor");
    assert!(e.message.contains("\"f9\""), "{e}");

    let mut s = Scenario::builtin("section-4").expect("built-in");
    s.vehicles[1].successor = Some("f2".into());
    let e = s.validate().unwrap_err();
    assert_eq!(e.field, "vehicles[1].successor");
    assert!(e.message.contains("not a direct follower"), "{e}");

    let mut s = section_4_with_successor();
    s.vehicles[2].handover = Some(HandoverOffsetConfig {
        d_x: 0.0,
        d_y: -0.7,
        d_z: None,
    });
    let e = s.validate().unwrap_err();
    assert_eq!(e.field, "vehicles[2].handover.d_x");
    assert!(e.message.contains("d_x = 0"), "{e}");

    // A hand-over offset where there is no successor to follow, or on the successor itself.
    let mut s = Scenario::builtin("section-4").expect("built-in");
    s.vehicles[2].handover = Some(HandoverOffsetConfig {
        d_x: 0.35,
        d_y: -0.7,
        d_z: None,
    });
    assert_eq!(s.validate().unwrap_err().field, "vehicles[2].handover");
    let mut s = section_4_with_successor();
    s.vehicles[1].handover = Some(HandoverOffsetConfig {
        d_x: 0.35,
        d_y: -0.7,
        d_z: None,
    });
    assert_eq!(s.validate().unwrap_err().field, "vehicles[1].handover");

    // Lemma 2 against the lost leader's path: |d_x κ| ≥ 1.
    let mut s = section_4_with_successor();
    s.vehicles[2].handover = Some(HandoverOffsetConfig {
        d_x: 50.0,
        d_y: -0.7,
        d_z: None,
    });
    let e = s.validate().unwrap_err();
    assert_eq!(e.field, "vehicles[2].handover.d_x");
    assert!(e.message.contains("50"), "{e}");
}
