//! A campaign's grid of parameters: each `--grid FIELD=V1,V2,...` is one axis, and the
//! campaign flies every combination of the axes' values (its variants), each with the same
//! seeds.
//!
//! `FIELD` is a dotted TOML path into the scenario as `echelon check` prints it (every default
//! filled in): `defaults.generator.k1`, `formation.trigger_e_max_m`, `mocap.rate_hz`. An array
//! of tables takes an element's `name` or its index: `vehicles.f1.offset_m`, `faults.0.at_s`
//! (`faults[0].at_s` is the same). Each value is a TOML value (`0.2`, `[0.35, 0.3, -0.3]`,
//! `{ uniform = [10, 20] }`, `"torque"`); a bare word is a string. Values are separated by
//! commas outside brackets, braces and quotes. A field that does not exist, or a value of
//! another type than the scenario's (an integer where it has a float is that float), is an
//! error naming the field and the value, before anything flies; each variant is then read
//! back as a scenario and validated.

use crate::exit::RunError;
use echelon_core::scenario::{Scenario, ValidScenario};

/// One `--grid` axis: a field and the values it takes.
#[derive(Debug, Clone, PartialEq)]
pub struct GridAxis {
    /// The field as given (`vehicles.f1.offset_m`).
    pub field: String,
    /// Its path's segments (`["vehicles", "f1", "offset_m"]`).
    path: Vec<String>,
    /// The values, parsed.
    pub values: Vec<toml::Value>,
    /// The values as given, trimmed (for labels and `campaign.json`).
    pub texts: Vec<String>,
}

/// One combination of the axes' values, as a validated scenario.
#[derive(Debug, Clone)]
pub struct Variant {
    /// Its index (the first axis varies slowest).
    pub index: usize,
    /// `field=value` of each axis, joined by ", " ("base" without a grid).
    pub label: String,
    /// The scenario it flies (ranges still in `[[faults]]`: each run draws them).
    pub scenario: ValidScenario,
}

/// Splits `s` at the commas outside `[]`, `{}` and quotes.
fn split_values(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut depth = 0_i32;
    let mut quote: Option<char> = None;
    let mut cur = String::new();
    for c in s.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                ',' if depth == 0 => {
                    out.push(cur.trim().to_string());
                    cur.clear();
                    continue;
                }
                _ => {}
            },
        }
        cur.push(c);
    }
    out.push(cur.trim().to_string());
    out
}

/// A TOML value, or a bare word as a string.
fn parse_value(text: &str) -> Result<toml::Value, String> {
    match text.parse::<toml::Value>() {
        Ok(v) => Ok(v),
        Err(_)
            if !text.is_empty()
                && text
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')) =>
        {
            Ok(toml::Value::String(text.to_string()))
        }
        Err(e) => Err(format!(
            "{text:?} is not a TOML value ({})",
            e.to_string().trim()
        )),
    }
}

impl GridAxis {
    /// Parses one `--grid` argument, `FIELD=V1,V2,...`.
    pub fn parse(arg: &str) -> Result<Self, RunError> {
        let usage = |m: String| RunError::Usage(format!("--grid {arg:?}: {m}"));
        let Some((field, values)) = arg.split_once('=') else {
            return Err(usage(
                "expected FIELD=V1,V2,... (e.g. defaults.generator.k1=0.2,0.3)".into(),
            ));
        };
        let field = field.trim().to_string();
        let path: Vec<String> = field
            .replace('[', ".")
            .replace(']', "")
            .split('.')
            .map(|s| s.trim().to_string())
            .collect();
        if path.iter().any(String::is_empty) {
            return Err(usage(format!(
                "{field:?} is not a dotted field path (e.g. defaults.generator.k1)"
            )));
        }
        match path[0].as_str() {
            "seed" => {
                return Err(usage(
                    "the runs' seeds come from --seed and --runs, not from the grid".into(),
                ));
            }
            "clock" => return Err(usage("a campaign's runs are all lockstep".into())),
            _ => {}
        }
        let texts = split_values(values);
        if texts.iter().any(String::is_empty) {
            return Err(usage(format!("an empty value in {values:?}")));
        }
        let mut parsed = Vec::new();
        for t in &texts {
            parsed.push(parse_value(t).map_err(|m| usage(format!("{field}: {m}")))?);
        }
        for (i, t) in texts.iter().enumerate() {
            if texts[..i].contains(t) {
                return Err(usage(format!("{field}: value {t} is given twice")));
            }
        }
        Ok(Self {
            field,
            path,
            values: parsed,
            texts,
        })
    }

    /// `FIELD=V1,V2,...`, normalised (as `campaign.json` keeps it).
    pub fn spec(&self) -> String {
        format!("{}={}", self.field, self.texts.join(","))
    }
}

fn is_scalar(v: &toml::Value) -> bool {
    !matches!(v, toml::Value::Array(_) | toml::Value::Table(_))
}

/// `new` in the scenario's type `old`: an integer where the scenario has a float is that float
/// (also inside arrays); another scalar type, or an array for a scalar (or the other way
/// round), is an error. Tables and untagged forms (a number or a range) are left to the
/// scenario's reader.
fn coerce(old: &toml::Value, new: &toml::Value) -> Result<toml::Value, String> {
    use toml::Value as V;
    match (old, new) {
        (V::Float(_), V::Integer(i)) => Ok(V::Float(*i as f64)),
        (V::Array(o), V::Array(n)) => n
            .iter()
            .enumerate()
            .map(|(k, x)| match o.get(k).or(o.first()) {
                Some(t) => coerce(t, x),
                None => Ok(x.clone()),
            })
            .collect::<Result<Vec<_>, _>>()
            .map(V::Array),
        (o, n) if is_scalar(o) && is_scalar(n) && o.type_str() != n.type_str() => Err(format!(
            "expected {} {} (the scenario has {o}), got {} {} {n}",
            article(o.type_str()),
            o.type_str(),
            article(n.type_str()),
            n.type_str()
        )),
        (V::Array(_), n) if is_scalar(n) => Err(format!(
            "expected an array (the scenario has {old}), got {} {} {n}",
            article(n.type_str()),
            n.type_str()
        )),
        (o, V::Array(_)) if is_scalar(o) => Err(format!(
            "expected {} {} (the scenario has {o}), got an array {new}",
            article(o.type_str()),
            o.type_str()
        )),
        _ => Ok(new.clone()),
    }
}

fn article(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    }
}

/// The keys of a table, or the names (else indices) of an array's elements, for messages.
fn members(v: &toml::Value) -> String {
    match v {
        toml::Value::Table(t) => t.keys().cloned().collect::<Vec<_>>().join(", "),
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .map(|(i, e)| {
                e.get("name")
                    .and_then(toml::Value::as_str)
                    .map_or_else(|| i.to_string(), str::to_string)
            })
            .collect::<Vec<_>>()
            .join(", "),
        _ => String::new(),
    }
}

/// Sets `axis`'s field in `doc` (a scenario as a TOML value) to `value`.
fn set_field(doc: &mut toml::Value, axis: &GridAxis, value: &toml::Value) -> Result<(), String> {
    let mut cur = doc;
    for (k, seg) in axis.path.iter().enumerate() {
        let within = if k == 0 {
            "the scenario".to_string()
        } else {
            axis.path[..k].join(".")
        };
        cur = match cur {
            toml::Value::Table(t) => {
                if !t.contains_key(seg) {
                    let t = toml::Value::Table(t.clone());
                    return Err(format!(
                        "{within} has no field {seg:?} (its fields: {})",
                        members(&t)
                    ));
                }
                match t.get_mut(seg) {
                    Some(v) => v,
                    None => return Err(format!("{within} has no field {seg:?}")),
                }
            }
            toml::Value::Array(a) => {
                let at = match seg.parse::<usize>() {
                    Ok(i) if i < a.len() => Some(i),
                    Ok(_) => None,
                    Err(_) => a
                        .iter()
                        .position(|e| e.get("name").and_then(toml::Value::as_str) == Some(seg)),
                };
                let Some(i) = at else {
                    let all = members(&toml::Value::Array(a.clone()));
                    return Err(format!(
                        "{within} has no element {seg:?} (by name or index; it has: {all})"
                    ));
                };
                &mut a[i]
            }
            other => {
                return Err(format!(
                    "{within} is {} {}, not a table: it has no field {seg:?}",
                    article(other.type_str()),
                    other.type_str()
                ));
            }
        };
    }
    *cur = coerce(cur, value)?;
    Ok(())
}

/// Every variant of `base` that `axes` make (one, "base", without axes), each read back and
/// validated; `source` names the scenario in errors. Nothing is written.
pub fn variants(
    base: &Scenario,
    axes: &[GridAxis],
    source: &str,
) -> Result<Vec<Variant>, RunError> {
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.field == a.field) {
            return Err(RunError::Usage(format!(
                "--grid {}: the field is given twice",
                a.field
            )));
        }
    }
    let doc = toml::Value::try_from(base)
        .map_err(|e| RunError::failed("writing the scenario as TOML", e))?;
    let total: usize = axes.iter().map(|a| a.values.len()).product();
    let mut out = Vec::with_capacity(total);
    for index in 0..total {
        // Mixed radix, the last axis fastest.
        let mut rest = index;
        let mut picks = vec![0; axes.len()];
        for (k, a) in axes.iter().enumerate().rev() {
            picks[k] = rest % a.values.len();
            rest /= a.values.len();
        }
        let mut d = doc.clone();
        let mut label = Vec::new();
        for (a, &p) in axes.iter().zip(&picks) {
            let assignment = format!("{}={}", a.field, a.texts[p]);
            set_field(&mut d, a, &a.values[p])
                .map_err(|m| RunError::Usage(format!("--grid {assignment}: {m}")))?;
            label.push(assignment);
        }
        let label = if label.is_empty() {
            "base".to_string()
        } else {
            label.join(", ")
        };
        let scenario: Scenario = d.try_into().map_err(|e: toml::de::Error| {
            RunError::Usage(format!(
                "--grid {label}: the scenario does not read back: {}",
                e.to_string().trim().replace('\n', " ")
            ))
        })?;
        let scenario = scenario.validated().map_err(|e| {
            if axes.is_empty() {
                e.in_file(source)
            } else {
                e.in_file(format!("{source} with --grid {label}"))
            }
        })?;
        out.push(Variant {
            index,
            label,
            scenario,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Scenario {
        Scenario::parse_builtin("section-4").unwrap()
    }

    fn err(axes: &[&str]) -> String {
        let axes: Vec<GridAxis> = axes.iter().map(|a| GridAxis::parse(a).unwrap()).collect();
        variants(&base(), &axes, "section-4")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn values_split_at_top_level_commas() {
        assert_eq!(
            split_values("[0.35, 0.3, -0.3],[1, 2, 3]"),
            ["[0.35, 0.3, -0.3]", "[1, 2, 3]"]
        );
        assert_eq!(
            split_values("{ uniform = [1, 2] }, 3"),
            ["{ uniform = [1, 2] }", "3"]
        );
        assert_eq!(split_values("\"a,b\",c"), ["\"a,b\"", "c"]);
    }

    #[test]
    fn a_grid_multiplies_the_variants_and_sets_each_field() {
        let axes = [
            GridAxis::parse("defaults.generator.k1=0.2,0.3").unwrap(),
            GridAxis::parse("vehicles.f1.offset_m=[0.35,0.4,-0.3],[0.3,0.35,-0.3]").unwrap(),
            GridAxis::parse("formation.rejoin_frames=10,20").unwrap(),
        ];
        let v = variants(&base(), &axes, "section-4").unwrap();
        assert_eq!(v.len(), 8);
        assert_eq!(
            v[5].label,
            "defaults.generator.k1=0.3, vehicles.f1.offset_m=[0.35,0.4,-0.3], formation.rejoin_frames=20"
        );
        let s = &v[5].scenario;
        assert_eq!(s.defaults.generator.k1, 0.3);
        assert_eq!(s.vehicle("f1").unwrap().offset_m, Some([0.35, 0.4, -0.3]));
        assert_eq!(s.formation.rejoin_frames, 20);
        // Untouched fields are the base's.
        assert_eq!(
            s.vehicle("f2").unwrap().offset_m,
            base().vehicles[2].offset_m
        );
        let plain = variants(&base(), &[], "section-4").unwrap();
        assert_eq!(plain.len(), 1);
        assert_eq!(plain[0].label, "base");
        assert_eq!(plain[0].scenario.scenario(), &base());
        // An integer for a float is that float.
        let one = variants(
            &base(),
            &[GridAxis::parse("defaults.generator.k1=1").unwrap()],
            "s",
        )
        .unwrap();
        assert_eq!(one[0].scenario.defaults.generator.k1, 1.0);
    }

    #[test]
    fn unknown_fields_and_wrong_types_are_named() {
        let e = err(&["defaults.generator.k9=0.2"]);
        assert!(e.contains("defaults.generator.k9=0.2"), "{e}");
        assert!(e.contains("no field \"k9\""), "{e}");
        assert!(e.contains("k1"), "the fields it has: {e}");
        let e = err(&["vehicles.f9.offset_m=[1,2,3]"]);
        assert!(
            e.contains("no element \"f9\"") && e.contains("leader, f1, f2"),
            "{e}"
        );
        let e = err(&["defaults.generator.k1=abc"]);
        assert!(e.contains("defaults.generator.k1=abc"), "{e}");
        assert!(e.contains("expected a float"), "{e}");
        let e = err(&["vehicles.f1.offset_m=0.3"]);
        assert!(e.contains("expected an array"), "{e}");
        assert!(e.contains("got a float 0.3"), "{e}");
        assert!(GridAxis::parse("seed=1,2").is_err());
        assert!(GridAxis::parse("clock=real_time").is_err());
        let e = err(&["formation.rejoin_frames=1.5"]);
        assert!(e.contains("expected an integer"), "{e}");
        // Valid TOML of the right type that the scenario refuses: the validation's error.
        let e = err(&["defaults.generator.k1=-1"]);
        assert!(e.contains("with --grid defaults.generator.k1=-1"), "{e}");
        assert!(e.contains("k1"), "{e}");
        assert!(GridAxis::parse("defaults.generator.k1").is_err());
        assert!(GridAxis::parse("defaults..k1=1").is_err());
        assert!(GridAxis::parse("defaults.generator.k1=1,,2").is_err());
        assert!(GridAxis::parse("defaults.generator.k1=1,1").is_err());
        let e = err(&["defaults.generator.k1=1", "defaults.generator.k1=2"]);
        assert!(e.contains("given twice"), "{e}");
    }
}
