//! A Foxglove layout for one swarm: the 3D scene of [`crate::foxglove`]'s channels, the paper's
//! error plots from the Echelon topics, and the `/log` panel.
//!
//! Foxglove's plot panels name topics in full (`<swarm>/<vehicle>/status`), so a layout fits one
//! swarm and one set of vehicles: [`layout_json`] makes it for any. `echelon run` writes one
//! beside every recording (`foxglove-layout.json`); `docs/foxglove-layout.json` is the one for
//! `section-4` flown as swarm `section-4` (a test compares it with this module's output).
//!
//! ```
//! use echelon_core::scenario::Scenario;
//! use echelon_recorder::foxglove_layout::layout_json;
//!
//! let layout = layout_json("demo", &Scenario::builtin("section-4").unwrap());
//! assert!(layout.contains("\"\\\"demo/f1/status\\\".formation_error_m\""));
//! let parsed: serde_json::Value = serde_json::from_str(&layout).unwrap();
//! assert_eq!(parsed["configById"]["RosOut!log"]["topicToRender"], "/log");
//! ```

use echelon_bus::{TopicKind, service_name};
use echelon_core::scenario::Scenario;
use serde_json::{Value, json};

use crate::foxglove::{LOG_TOPIC, SCENE_TOPIC, TF_TOPIC, WORLD_FRAME, reference_path_topic};

/// Plot colours, one per vehicle in scenario order (repeating after eight).
const PALETTE: [&str; 8] = [
    "#f0b429", "#4e98e2", "#e25d4e", "#5cb85c", "#9b59b6", "#1abc9c", "#e67e22", "#95a5a6",
];

/// One plot series: `field` of `<swarm>/<vehicle>/<kind>`.
fn series(swarm: &str, vehicle: &str, kind: TopicKind, field: &str, color: &str) -> Value {
    json!({
        "value": format!("\"{}\".{field}", service_name(swarm, vehicle, kind)),
        "enabled": true,
        "timestampMethod": "receiveTime",
        "label": format!("{vehicle} {field}"),
        "color": color,
    })
}

fn plot(title: &str, paths: Vec<Value>) -> Value {
    json!({
        "title": title,
        "paths": paths,
        "showLegend": true,
        "legendDisplay": "floating",
        "showXAxisLabels": true,
        "showYAxisLabels": true,
        "isSynced": true,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
        "yAxisLabel": "m",
    })
}

/// The layout of swarm `swarm` flying `scenario`, as pretty JSON (Foxglove: Layouts → Import
/// from file): a 3D panel following [`WORLD_FRAME`] with `/tf`, `/scene` and every vehicle's
/// reference path; plots of every follower's formation error and `e_z` (34) and of every
/// vehicle's tracking error; the Log panel on `/log`.
pub fn layout_json(swarm: &str, scenario: &Scenario) -> String {
    let vehicles: Vec<(&str, bool, &str)> = scenario
        .vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            (
                v.name.as_str(),
                v.leader.is_some(),
                PALETTE[i % PALETTE.len()],
            )
        })
        .collect();
    let mut topics = serde_json::Map::new();
    topics.insert(TF_TOPIC.into(), json!({ "visible": true }));
    topics.insert(SCENE_TOPIC.into(), json!({ "visible": true }));
    for (name, _, color) in &vehicles {
        topics.insert(
            reference_path_topic(name),
            json!({
                "visible": true,
                "type": "line",
                "lineWidth": 0.01,
                "gradient": [format!("{color}ff"), format!("{color}33")],
            }),
        );
    }
    let followers = || vehicles.iter().filter(|(_, follower, _)| *follower);
    let formation = followers()
        .map(|(n, _, c)| series(swarm, n, TopicKind::Status, "formation_error_m", c))
        .collect();
    let tracking = vehicles
        .iter()
        .map(|(n, _, c)| series(swarm, n, TopicKind::Status, "tracking_error_m", c))
        .collect();
    let e_z = followers()
        .map(|(n, _, c)| series(swarm, n, TopicKind::Reference, "e_z_m", c))
        .collect();
    let layout = json!({
        "configById": {
            "3D!echelon": {
                "cameraState": {
                    "perspective": true, "distance": 7.0, "phi": 55.0, "thetaOffset": -60.0,
                    "targetOffset": [0, 0, 1.2], "target": [0, 0, 0],
                    "targetOrientation": [0, 0, 0, 1], "fovy": 45, "near": 0.01, "far": 500,
                },
                "followMode": "follow-none",
                "followTf": WORLD_FRAME,
                "scene": { "transforms": { "showLabel": true, "axisScale": 0.15, "lineWidth": 1 } },
                "transforms": { "frame:world": { "visible": true }, "frame:ned": { "visible": false } },
                "topics": topics,
                "layers": {
                    "grid": {
                        "visible": true, "frameLocked": true, "label": "Grid",
                        "instanceId": "grid", "layerId": "foxglove.Grid", "frameId": WORLD_FRAME,
                        "size": 6, "divisions": 12, "lineWidth": 1, "color": "#248eff66",
                        "position": [0, 0, 0], "rotation": [0, 0, 0],
                    }
                },
                "imageMode": {},
            },
            "Plot!formation": plot("Formation error |(e1, e_z)| [m] (status formation_error_m)", formation),
            "Plot!tracking": plot("Tracking error |p - p_ref| [m] (status tracking_error_m)", tracking),
            "Plot!ez": plot("Vertical error e_z (eq. 34) [m] (reference e_z_m)", e_z),
            "RosOut!log": { "searchTerms": [], "minLogLevel": 1, "topicToRender": LOG_TOPIC },
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": { "speed": 1 },
        "layout": {
            "direction": "row",
            "splitPercentage": 58,
            "first": "3D!echelon",
            "second": {
                "direction": "column",
                "splitPercentage": 25,
                "first": "Plot!formation",
                "second": {
                    "direction": "column",
                    "splitPercentage": 33,
                    "first": "Plot!tracking",
                    "second": {
                        "direction": "column",
                        "splitPercentage": 50,
                        "first": "Plot!ez",
                        "second": "RosOut!log",
                    },
                },
            },
        },
    });
    let mut text = serde_json::to_string_pretty(&layout).unwrap_or_default();
    text.push('\n');
    text
}
