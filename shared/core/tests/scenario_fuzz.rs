//! Property-based fuzzing (stable Rust, proptest) of the scenario parser and validator: whatever
//! the text, parsing, validating and building a simulator from a validated scenario never panic;
//! a rejected scenario's error names a field or a line.

use echelon_core::scenario::{BUILTIN, Scenario, ScenarioErrorKind};
use echelon_core::sim::Simulation;
use proptest::prelude::*;

fn check(text: &str) {
    match Scenario::parse(text, None) {
        Ok(s) => match s.validated() {
            Ok(valid) => {
                let _ = Simulation::from_valid(&valid);
            }
            // A validation error names the field (every check has one).
            Err(e) => assert!(!e.field.is_empty() && !e.message.is_empty(), "{e:?}"),
        },
        // A parse error names the line (a missing top-level field has none to name).
        Err(e) => assert!(
            e.message.starts_with("line ") || e.kind == ScenarioErrorKind::MissingField,
            "{e:?}"
        ),
    }
}

/// Numbers a careless or hostile scenario may hold.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("0.0".to_string()),
        Just("-1.0".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("0".to_string()),
        Just("18446744073709551615".to_string()),
        Just("\"x\"".to_string()),
        (-1e3f64..1e3).prop_map(|x| format!("{x:?}")),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Arbitrary text.
    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
        check(&text);
    }

    /// A built-in scenario with one number replaced, one line deleted or duplicated.
    #[test]
    fn mutated_scenarios_never_panic(which in 0usize..3, line in 0usize..200, pick in 0usize..8, n in number(), op in 0u8..3) {
        let text = BUILTIN[which].1;
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let i = line % lines.len();
        match op {
            0 => {
                // Replace the `pick`-th numeric token of the line.
                let l = lines[i].clone();
                let tokens: Vec<(usize, usize)> = l
                    .char_indices()
                    .filter(|(_, c)| c.is_ascii_digit())
                    .map(|(j, _)| j)
                    .fold(Vec::new(), |mut acc: Vec<(usize, usize)>, j| {
                        match acc.last_mut() {
                            Some((_, end)) if *end == j => *end = j + 1,
                            _ => acc.push((j, j + 1)),
                        }
                        acc
                    });
                if !tokens.is_empty() {
                    let (a, b) = tokens[pick % tokens.len()];
                    lines[i] = format!("{}{}{}", &l[..a], n, &l[b..]);
                }
            }
            1 => {
                lines.remove(i);
            }
            _ => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
        }
        check(&lines.join("\n"));
    }
}
