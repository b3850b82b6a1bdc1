//! A campaign's table: the recovery metrics of every applied fault of every run, by fault kind
//! (the action and the target's role: "kill brain", "freeze plant", "untracked") and grid
//! variant, as p50 / p95 / max (nearest rank).
//!
//! A run's summary (`echelon run --summary`) is read as JSON ([`serde_json::Value`]), so that
//! this module depends on the keys only: `duration_s`, and `faults`, one object per applied
//! fault with `fault`, `index`, `action`, `target`, `applied_frame`, `applied_time_s`,
//! `ended_frame`, `reactions` (`{ vehicle, state, frames_after_fault }`), `frames_to_formation`,
//! `worst_formation_error_m`, `least_separation_m` and `landed`. A missing key is an error
//! naming the summary file and the key; a summary without `faults` at all had no fault applied
//! (a row "no fault").
//!
//! A run that failed (non-zero exit) counts in the rows of the faults its seed drew for it
//! (column `failed`), whether or not they were applied.

use serde_json::Value;
use std::path::Path;

/// The fault kind of runs with no applied fault.
pub const NO_FAULT: &str = "no fault";

/// One applied fault, as a run's summary gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct AppliedFault {
    /// Its kind ([`fault_kind`]).
    pub kind: String,
    /// Frames from the fault to the first vehicle's reaction (a change of brain state), when
    /// any reacted.
    pub first_reaction_frames: Option<f64>,
    /// Frames from the fault until the formation was back within its bound; `None`: never.
    pub frames_to_formation: Option<f64>,
    /// The worst formation error after the fault, m.
    pub worst_formation_error_m: Option<f64>,
    /// The least separation after the fault, m.
    pub least_separation_m: Option<f64>,
    /// How many vehicles landed after it.
    pub landed: usize,
}

/// What became of one run of a campaign.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// It flew to the end: the faults its summary says were applied.
    Flown(Vec<AppliedFault>),
    /// It failed: the kinds of the faults its seed drew for it.
    Failed(Vec<String>),
}

/// One run: its variant and what became of it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// Its grid variant's index.
    pub variant: usize,
    /// Flown or failed.
    pub outcome: Outcome,
}

/// "kill brain" for `kill` on `f1/brain`, "kill mocap" on `mocap`, "untracked" on a vehicle.
pub fn fault_kind(action: &str, target: &str) -> String {
    match target.split_once('/') {
        Some((_, role)) => format!("{action} {role}"),
        None if target == "mocap" || target == "recorder" => format!("{action} {target}"),
        None => action.to_string(),
    }
}

fn kind_rank(kind: &str) -> (usize, usize, String) {
    if kind == NO_FAULT {
        return (usize::MAX, 0, kind.to_string());
    }
    let (action, role) = kind.split_once(' ').unwrap_or((kind, ""));
    let a = echelon_core::faults::ActionKind::ALL
        .iter()
        .position(|x| x.as_str() == action)
        .unwrap_or(usize::MAX - 1);
    let r = ["brain", "plant", "mocap", "recorder", ""]
        .iter()
        .position(|x| *x == role)
        .unwrap_or(5);
    (a, r, kind.to_string())
}

/// Reads key `key` of `obj` (at `at`, for messages) with `get`, which says what it expected.
fn field<'a, T>(
    obj: &'a serde_json::Map<String, Value>,
    at: &str,
    key: &str,
    expected: &str,
    get: impl Fn(&'a Value) -> Option<T>,
) -> Result<T, String> {
    let v = obj
        .get(key)
        .ok_or_else(|| format!("{at}: missing key {key:?}"))?;
    get(v).ok_or_else(|| format!("{at}.{key}: expected {expected}, got {v}"))
}

fn whole(v: &Value) -> Option<f64> {
    v.as_u64().map(|n| n as f64)
}

fn whole_or_null(v: &Value) -> Option<Option<f64>> {
    if v.is_null() {
        Some(None)
    } else {
        whole(v).map(Some)
    }
}

fn number_or_null(v: &Value) -> Option<Option<f64>> {
    if v.is_null() {
        Some(None)
    } else {
        v.as_f64().map(Some)
    }
}

fn string_or_null(v: &Value) -> Option<Option<&str>> {
    if v.is_null() {
        Some(None)
    } else {
        v.as_str().map(Some)
    }
}

/// The applied faults of a run's summary `text` (read from `path`, for messages). Errors name
/// the file and the key.
pub fn summary_faults(path: &Path, text: &str) -> Result<Vec<AppliedFault>, String> {
    let file = path.display();
    let doc: Value =
        serde_json::from_str(text).map_err(|e| format!("{file}: not a run summary: {e}"))?;
    let top = doc
        .as_object()
        .ok_or_else(|| format!("{file}: not a run summary: expected a JSON object"))?;
    let Some(faults) = top.get("faults") else {
        return Ok(Vec::new());
    };
    let faults = faults
        .as_array()
        .ok_or_else(|| format!("{file}: faults: expected an array, got {faults}"))?;
    let mut out = Vec::with_capacity(faults.len());
    for (i, f) in faults.iter().enumerate() {
        let at = format!("faults[{i}]");
        let o = f
            .as_object()
            .ok_or_else(|| format!("{file}: {at}: expected an object, got {f}"))?;
        let one = || -> Result<AppliedFault, String> {
            field(o, &at, "fault", "a string", Value::as_str)?;
            field(o, &at, "index", "a whole number or null", whole_or_null)?;
            let action = field(o, &at, "action", "a string", Value::as_str)?;
            let target = field(o, &at, "target", "a string", Value::as_str)?;
            field(o, &at, "applied_frame", "a whole number", whole)?;
            field(o, &at, "applied_time_s", "a number", Value::as_f64)?;
            field(
                o,
                &at,
                "ended_frame",
                "a whole number or null",
                whole_or_null,
            )?;
            let reactions = field(o, &at, "reactions", "an array", Value::as_array)?;
            let mut first: Option<f64> = None;
            for (k, r) in reactions.iter().enumerate() {
                let rat = format!("{at}.reactions[{k}]");
                let r = r
                    .as_object()
                    .ok_or_else(|| format!("{rat}: expected an object, got {r}"))?;
                field(r, &rat, "vehicle", "a string", Value::as_str)?;
                let state = field(r, &rat, "state", "a string or null", string_or_null)?;
                let frames = field(
                    r,
                    &rat,
                    "frames_after_fault",
                    "a whole number or null",
                    whole_or_null,
                )?;
                if let (Some(_), Some(n)) = (state, frames) {
                    first = Some(first.map_or(n, |m| m.min(n)));
                }
            }
            let frames_to_formation = field(
                o,
                &at,
                "frames_to_formation",
                "a whole number or null",
                whole_or_null,
            )?;
            let worst = field(
                o,
                &at,
                "worst_formation_error_m",
                "a number or null",
                number_or_null,
            )?;
            let least = field(
                o,
                &at,
                "least_separation_m",
                "a number or null",
                number_or_null,
            )?;
            let landed = field(o, &at, "landed", "an array of vehicle names", |v| {
                v.as_array()
                    .filter(|a| a.iter().all(Value::is_string))
                    .map(Vec::len)
            })?;
            Ok(AppliedFault {
                kind: fault_kind(action, target),
                first_reaction_frames: first,
                frames_to_formation,
                worst_formation_error_m: worst,
                least_separation_m: least,
                landed,
            })
        };
        out.push(one().map_err(|m| format!("{file}: {m}"))?);
    }
    Ok(out)
}

/// The values of one metric in one row, sorted, with their p50, p95 and max (nearest rank).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Metric {
    /// Every value, ascending.
    pub values: Vec<f64>,
}

impl Metric {
    fn new(mut values: Vec<f64>) -> Self {
        values.retain(|v| v.is_finite());
        values.sort_by(f64::total_cmp);
        Self { values }
    }
    /// The `p`-th percentile (0 < p <= 100), nearest rank: the smallest value with at least
    /// `p` % of the values at or below it.
    pub fn percentile(&self, p: f64) -> Option<f64> {
        let n = self.values.len();
        if n == 0 {
            return None;
        }
        let rank = ((p / 100.0) * n as f64).ceil() as usize;
        self.values.get(rank.clamp(1, n) - 1).copied()
    }
    /// The median.
    pub fn p50(&self) -> Option<f64> {
        self.percentile(50.0)
    }
    /// The 95th percentile.
    pub fn p95(&self) -> Option<f64> {
        self.percentile(95.0)
    }
    /// The largest value.
    pub fn max(&self) -> Option<f64> {
        self.values.last().copied()
    }
    /// The smallest value.
    pub fn min(&self) -> Option<f64> {
        self.values.first().copied()
    }
}

/// One row of the table: one fault kind in one grid variant.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The variant's index.
    pub variant: usize,
    /// The variant's label ("base" without a grid).
    pub variant_label: String,
    /// The fault kind, or [`NO_FAULT`].
    pub kind: String,
    /// Runs with a fault of this kind: flown with it applied, or failed with it drawn.
    pub runs: usize,
    /// Of those, the runs that failed.
    pub failed: usize,
    /// Faults of this kind applied in the flown runs.
    pub faults: usize,
    /// Frames to the first reaction.
    pub reaction_frames: Metric,
    /// Frames back to formation (faults that got back).
    pub formation_frames: Metric,
    /// Faults after which the formation never got back within its bound.
    pub never_back: usize,
    /// Worst formation error after the fault, m.
    pub worst_error_m: Metric,
    /// Least separation after the fault, m.
    pub least_separation_m: Metric,
    /// Faults after which at least one vehicle landed.
    pub landed: usize,
}

impl Row {
    /// The row's name in figures: the kind, with the variant when there are several.
    pub fn name(&self, variants: usize) -> String {
        if variants > 1 {
            format!("{} [v{}]", self.kind, self.variant)
        } else {
            self.kind.clone()
        }
    }
}

/// The rows of `results`, by variant (in order) and kind (in the order of the actions in
/// `[[faults]]`'s doc, then brain, plant, mocap, recorder; "no fault" last). `labels[i]` is
/// variant `i`'s label.
pub fn rows(results: &[RunResult], labels: &[String]) -> Vec<Row> {
    use std::collections::BTreeMap;
    #[derive(Default)]
    struct Acc {
        runs: usize,
        failed: usize,
        faults: Vec<AppliedFault>,
    }
    let mut acc: BTreeMap<(usize, (usize, usize, String)), Acc> = BTreeMap::new();
    for r in results {
        match &r.outcome {
            Outcome::Flown(faults) => {
                let mut kinds: Vec<&str> = faults.iter().map(|f| f.kind.as_str()).collect();
                if kinds.is_empty() {
                    kinds.push(NO_FAULT);
                }
                kinds.sort_unstable();
                kinds.dedup();
                for k in kinds {
                    acc.entry((r.variant, kind_rank(k))).or_default().runs += 1;
                }
                for f in faults {
                    acc.entry((r.variant, kind_rank(&f.kind)))
                        .or_default()
                        .faults
                        .push(f.clone());
                }
            }
            Outcome::Failed(drawn) => {
                let mut kinds: Vec<&str> = drawn.iter().map(String::as_str).collect();
                if kinds.is_empty() {
                    kinds.push(NO_FAULT);
                }
                kinds.sort_unstable();
                kinds.dedup();
                for k in kinds {
                    let a = acc.entry((r.variant, kind_rank(k))).or_default();
                    a.runs += 1;
                    a.failed += 1;
                }
            }
        }
    }
    acc.into_iter()
        .map(|((variant, (_, _, kind)), a)| {
            let metric = |f: fn(&AppliedFault) -> Option<f64>| {
                Metric::new(a.faults.iter().filter_map(f).collect())
            };
            Row {
                variant,
                variant_label: labels
                    .get(variant)
                    .cloned()
                    .unwrap_or_else(|| format!("v{variant}")),
                kind,
                runs: a.runs,
                failed: a.failed,
                faults: a.faults.len(),
                reaction_frames: metric(|f| f.first_reaction_frames),
                formation_frames: metric(|f| f.frames_to_formation),
                never_back: a
                    .faults
                    .iter()
                    .filter(|f| f.frames_to_formation.is_none())
                    .count(),
                worst_error_m: metric(|f| f.worst_formation_error_m),
                least_separation_m: metric(|f| f.least_separation_m),
                landed: a.faults.iter().filter(|f| f.landed > 0).count(),
            }
        })
        .collect()
}

fn num(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(String::new, |v| format!("{v:.decimals$}"))
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The CSV header of [`csv`].
pub const CSV_HEADER: &str = "variant,variant_label,kind,runs,failed_runs,faults,\
reaction_frames_p50,reaction_frames_p95,reaction_frames_max,\
formation_frames_p50,formation_frames_p95,formation_frames_max,never_back,\
worst_formation_error_m_p50,worst_formation_error_m_p95,worst_formation_error_m_max,\
least_separation_m_p50,least_separation_m_p95,least_separation_m_max,least_separation_m_min,\
landed";

/// The table as CSV: [`CSV_HEADER`], then one line per row (empty cells: no value).
pub fn csv(rows: &[Row]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        let three = |m: &Metric, d: usize| {
            format!(
                "{},{},{}",
                num(m.p50(), d),
                num(m.p95(), d),
                num(m.max(), d)
            )
        };
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.variant,
            csv_field(&r.variant_label),
            csv_field(&r.kind),
            r.runs,
            r.failed,
            r.faults,
            three(&r.reaction_frames, 0),
            three(&r.formation_frames, 0),
            r.never_back,
            three(&r.worst_error_m, 4),
            three(&r.least_separation_m, 4),
            num(r.least_separation_m.min(), 4),
            r.landed,
        );
    }
    s
}

/// The table as Markdown, with the variants' labels under it when there are several.
pub fn markdown(rows: &[Row], labels: &[String]) -> String {
    let cell = |m: &Metric, d: usize| {
        if m.values.is_empty() {
            "-".to_string()
        } else {
            format!(
                "{} / {} / {}",
                num(m.p50(), d),
                num(m.p95(), d),
                num(m.max(), d)
            )
        }
    };
    let mut s = String::from(
        "| variant | fault kind | runs | failed | faults | first reaction [frames] p50 / p95 / max | back in formation [frames] p50 / p95 / max | never back | worst formation error [m] p50 / p95 / max | least separation [m] p50 / p95 / max | closest [m] | landed |\n\
         | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for r in rows {
        s += &format!(
            "| v{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.variant,
            r.kind,
            r.runs,
            r.failed,
            r.faults,
            cell(&r.reaction_frames, 0),
            cell(&r.formation_frames, 0),
            r.never_back,
            cell(&r.worst_error_m, 3),
            cell(&r.least_separation_m, 3),
            r.least_separation_m
                .min()
                .map_or_else(|| "-".to_string(), |v| format!("{v:.3}")),
            r.landed,
        );
    }
    s += "\n";
    for (i, l) in labels.iter().enumerate() {
        s += &format!("- v{i}: {l}\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(action: &str, target: &str, reaction: Option<u64>, back: Option<u64>) -> String {
        let state = if reaction.is_some() {
            "\"hold\""
        } else {
            "null"
        };
        let fr = reaction.map_or("null".to_string(), |n| n.to_string());
        format!(
            r#"{{ "fault": "{target} {action} at 30 s", "index": 0, "action": "{action}",
                "target": "{target}", "applied_frame": 1500, "applied_time_s": 30.0,
                "ended_frame": 1600,
                "reactions": [ {{ "vehicle": "f2", "state": null, "frames_after_fault": null }},
                               {{ "vehicle": "f1", "state": {state}, "frames_after_fault": {fr} }} ],
                "frames_to_formation": {}, "worst_formation_error_m": 0.5,
                "least_separation_m": 0.3, "landed": [{}] }}"#,
            back.map_or("null".to_string(), |n| n.to_string()),
            if back.is_none() { "\"f1\"" } else { "" }
        )
    }

    fn summary(faults: &[String]) -> String {
        format!(
            r#"{{ "scenario": "s", "frames": 1250, "duration_s": 24.98, "faults": [{}] }}"#,
            faults.join(",")
        )
    }

    #[test]
    fn kinds_are_the_action_and_the_targets_role() {
        assert_eq!(fault_kind("kill", "f1/brain"), "kill brain");
        assert_eq!(fault_kind("freeze", "leader/plant"), "freeze plant");
        assert_eq!(fault_kind("kill", "mocap"), "kill mocap");
        assert_eq!(fault_kind("untracked", "leader"), "untracked");
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let m = Metric::new((1..=20).map(f64::from).collect());
        assert_eq!(m.p50(), Some(10.0));
        assert_eq!(m.p95(), Some(19.0));
        assert_eq!(m.max(), Some(20.0));
        assert_eq!(m.min(), Some(1.0));
        let one = Metric::new(vec![7.0]);
        assert_eq!(
            (one.p50(), one.p95(), one.max()),
            (Some(7.0), Some(7.0), Some(7.0))
        );
        assert_eq!(Metric::default().p50(), None);
    }

    #[test]
    fn a_summary_without_faults_is_no_fault_applied() {
        let p = Path::new("runs/0/summary.json");
        let none = summary_faults(p, r#"{ "scenario": "s", "duration_s": 24.98 }"#).unwrap();
        assert!(none.is_empty());
        let results = vec![
            RunResult {
                variant: 0,
                outcome: Outcome::Flown(none.clone()),
            },
            RunResult {
                variant: 0,
                outcome: Outcome::Flown(none),
            },
            RunResult {
                variant: 0,
                outcome: Outcome::Failed(vec![]),
            },
        ];
        let rows = rows(&results, &["base".into()]);
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].kind, NO_FAULT);
        assert_eq!((rows[0].runs, rows[0].failed, rows[0].faults), (3, 1, 0));
        let md = markdown(&rows, &["base".into()]);
        assert!(md.contains("| v0 | no fault | 3 | 1 | 0 | - |"), "{md}");
    }

    #[test]
    fn faults_are_read_and_counted_by_kind_and_variant() {
        let p = Path::new("runs/0/summary.json");
        let a = summary_faults(
            p,
            &summary(&[
                fault("kill", "f1/brain", Some(3), Some(400)),
                fault("untracked", "leader", Some(4), Some(30)),
            ]),
        )
        .unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a[0].kind, "kill brain");
        assert_eq!(a[0].first_reaction_frames, Some(3.0));
        assert_eq!(a[0].frames_to_formation, Some(400.0));
        assert_eq!(a[0].landed, 0);
        let b = summary_faults(p, &summary(&[fault("kill", "f2/brain", None, None)])).unwrap();
        assert_eq!(b[0].first_reaction_frames, None);
        assert_eq!(b[0].landed, 1);
        let results = vec![
            RunResult {
                variant: 0,
                outcome: Outcome::Flown(a.clone()),
            },
            RunResult {
                variant: 0,
                outcome: Outcome::Flown(b),
            },
            RunResult {
                variant: 0,
                outcome: Outcome::Failed(vec!["kill brain".into()]),
            },
            RunResult {
                variant: 1,
                outcome: Outcome::Flown(a),
            },
        ];
        let labels = vec!["k1=0.2".to_string(), "k1=0.3".to_string()];
        let rows = rows(&results, &labels);
        let names: Vec<(usize, &str)> = rows.iter().map(|r| (r.variant, r.kind.as_str())).collect();
        assert_eq!(
            names,
            [
                (0, "kill brain"),
                (0, "untracked"),
                (1, "kill brain"),
                (1, "untracked")
            ]
        );
        let k = &rows[0];
        assert_eq!(
            (k.runs, k.failed, k.faults, k.never_back, k.landed),
            (3, 1, 2, 1, 1)
        );
        assert_eq!(k.reaction_frames.values, [3.0]);
        assert_eq!(k.formation_frames.values, [400.0]);
        let csv = csv(&rows);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 5);
        assert_eq!(lines[0], CSV_HEADER);
        assert_eq!(
            lines[1].split(',').count(),
            CSV_HEADER.split(',').count(),
            "{}",
            lines[1]
        );
        assert!(
            lines[1].starts_with("0,k1=0.2,kill brain,3,1,2,3,3,3,400,400,400,1,"),
            "{}",
            lines[1]
        );
        let md = markdown(&rows, &labels);
        assert!(
            md.contains("| v0 | kill brain | 3 | 1 | 2 | 3 / 3 / 3 | 400 / 400 / 400 | 1 |"),
            "{md}"
        );
        assert!(md.contains("- v1: k1=0.3"), "{md}");
    }

    #[test]
    fn missing_keys_name_the_file_and_the_key() {
        let p = Path::new("c/runs/3/summary.json");
        let full = fault("kill", "f1/brain", Some(3), Some(400));
        for key in [
            "fault",
            "index",
            "action",
            "target",
            "applied_frame",
            "applied_time_s",
            "ended_frame",
            "reactions",
            "frames_to_formation",
            "worst_formation_error_m",
            "least_separation_m",
            "landed",
        ] {
            let mut v: Value = serde_json::from_str(&full).unwrap();
            v.as_object_mut().unwrap().remove(key);
            let e = summary_faults(p, &summary(&[v.to_string()])).unwrap_err();
            assert_eq!(
                e,
                format!("c/runs/3/summary.json: faults[0]: missing key {key:?}"),
                "{key}"
            );
        }
        let mut v: Value = serde_json::from_str(&full).unwrap();
        v["reactions"][1].as_object_mut().unwrap().remove("state");
        let e = summary_faults(p, &summary(&[v.to_string()])).unwrap_err();
        assert_eq!(
            e,
            "c/runs/3/summary.json: faults[0].reactions[1]: missing key \"state\""
        );
        let mut v: Value = serde_json::from_str(&full).unwrap();
        v["applied_frame"] = Value::from("soon");
        let e = summary_faults(p, &summary(&[v.to_string()])).unwrap_err();
        assert!(
            e.contains("faults[0].applied_frame: expected a whole number, got \"soon\""),
            "{e}"
        );
        let e = summary_faults(p, r#"{ "faults": 3 }"#).unwrap_err();
        assert!(e.contains("faults: expected an array"), "{e}");
        assert!(
            summary_faults(p, "{")
                .unwrap_err()
                .starts_with("c/runs/3/summary.json: not a run summary")
        );
    }
}
