//! How each bus payload is stored in a recording: JSON messages, a JSON Schema per payload kind
//! (so Foxglove decodes and plots them), and CSV columns with units.
//!
//! The payload types of [`echelon_messages`] carry no serde derives (they are zero-copy
//! `#[repr(C)]` types); this module mirrors each of them with a serde *remote* definition, so the
//! JSON in a recording decodes straight back into the very same types. The `reserved` padding
//! bytes are neither written nor read (they are always zero).
//!
//! ```
//! use echelon_recorder::codec::Payload;
//! use echelon_messages::Truth;
//!
//! let mut t = Truth { frame: 3, time_s: 0.06, ..Truth::default() };
//! t.position_ned_m = [1.0, 2.0, -1.5];
//! let json = t.to_json();
//! assert!(std::str::from_utf8(&json).unwrap().contains("\"position_ned_m\":[1.0,2.0,-1.5]"));
//! assert_eq!(Truth::from_json(&json).unwrap(), t);
//! assert_eq!(Truth::csv_header()[3], "position_ned_m_x [m]");
//! ```

use echelon_bus::TopicKind;
use echelon_messages::{Command, FaultEvent, Message, Pose, Reference, Status, Tick, Truth};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// The JSON Schema encoding name MCAP and Foxglove use.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// The MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

/// A bus payload as stored in a recording.
pub trait Payload: Message {
    /// The MCAP schema name (the payload's iceoryx2 type name, e.g. `echelon::Truth.v1`).
    const SCHEMA_NAME: &'static str = Self::TYPE_NAME;
    /// A one-line description of the payload (the schema's `description`).
    const DESCRIPTION: &'static str;
    /// The JSON Schema (draft 2020-12) of [`Payload::to_json`]'s output.
    fn json_schema() -> Value;
    /// The message as compact JSON.
    fn to_json(&self) -> Vec<u8>;
    /// Decodes [`Payload::to_json`]'s output (unknown keys are ignored, `reserved` is zero).
    fn from_json(bytes: &[u8]) -> Result<Self, serde_json::Error>;
    /// CSV column names with units, e.g. `time_s [s]`, `position_ned_m_x [m]`.
    fn csv_header() -> Vec<String>;
    /// This message's CSV cells, in [`Payload::csv_header`]'s order.
    fn csv_row(&self, out: &mut Vec<String>);
}

/// One field type: how it appears in a JSON Schema and in CSV.
trait Field {
    fn schema(description: String) -> Value;
    fn columns(name: &str, unit: &str, out: &mut Vec<String>);
    fn cells(&self, out: &mut Vec<String>);
}

fn column(name: &str, unit: &str) -> String {
    if unit.is_empty() {
        name.to_string()
    } else {
        format!("{name} [{unit}]")
    }
}

macro_rules! integer_field {
    ($($t:ty),*) => {$(
        impl Field for $t {
            fn schema(description: String) -> Value {
                json!({ "type": "integer", "minimum": 0, "description": description })
            }
            fn columns(name: &str, unit: &str, out: &mut Vec<String>) {
                out.push(column(name, unit));
            }
            fn cells(&self, out: &mut Vec<String>) {
                out.push(self.to_string());
            }
        }
    )*};
}
integer_field!(u8, u32, u64);

/// Shortest text that reads back to the same `f64` (Rust's `Display` is round-trip exact).
fn float_cell(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "NaN".to_string()
    }
}

impl Field for f64 {
    fn schema(description: String) -> Value {
        json!({ "type": "number", "description": description })
    }
    fn columns(name: &str, unit: &str, out: &mut Vec<String>) {
        out.push(column(name, unit));
    }
    fn cells(&self, out: &mut Vec<String>) {
        out.push(float_cell(*self));
    }
}

/// Component suffixes of an `N`-vector: x y (2), x y z (3), w x y z (4, quaternions).
const fn suffixes(n: usize) -> &'static [&'static str] {
    match n {
        2 => &["x", "y"],
        3 => &["x", "y", "z"],
        4 => &["w", "x", "y", "z"],
        _ => &[],
    }
}

impl<const N: usize> Field for [f64; N] {
    fn schema(description: String) -> Value {
        json!({
            "type": "array",
            "items": { "type": "number" },
            "minItems": N,
            "maxItems": N,
            "description": description,
        })
    }
    fn columns(name: &str, unit: &str, out: &mut Vec<String>) {
        let sfx = suffixes(N);
        for i in 0..N {
            let part = sfx.get(i).map_or_else(|| i.to_string(), |s| s.to_string());
            out.push(column(&format!("{name}_{part}"), unit));
        }
    }
    fn cells(&self, out: &mut Vec<String>) {
        out.extend(self.iter().map(|v| float_cell(*v)));
    }
}

macro_rules! payload {
    (
        $ty:ident = $remote:literal, $def:ident, $description:literal,
        { $($field:ident : $fty:ty => $unit:literal, $doc:literal;)* }
        reserved: $rty:ty
    ) => {
        #[derive(Serialize, Deserialize)]
        #[serde(remote = $remote)]
        struct $def {
            $($field: $fty,)*
            #[serde(skip)]
            #[allow(dead_code)]
            reserved: $rty,
        }

        impl Payload for $ty {
            const DESCRIPTION: &'static str = $description;

            fn json_schema() -> Value {
                let mut properties = serde_json::Map::new();
                $(
                    let description = if $unit.is_empty() {
                        $doc.to_string()
                    } else {
                        format!("{} [{}]", $doc, $unit)
                    };
                    properties.insert(
                        stringify!($field).to_string(),
                        <$fty as Field>::schema(description),
                    );
                )*
                json!({
                    "$schema": "https://json-schema.org/draft/2020-12/schema",
                    "title": <$ty as Message>::TYPE_NAME,
                    "description": $description,
                    "type": "object",
                    "properties": properties,
                    "required": [$(stringify!($field)),*],
                })
            }

            fn to_json(&self) -> Vec<u8> {
                let mut out = Vec::with_capacity(512);
                let mut ser = serde_json::Serializer::new(&mut out);
                // Serialising plain numbers into a Vec cannot fail.
                let _ = $def::serialize(self, &mut ser);
                out
            }

            fn from_json(bytes: &[u8]) -> Result<Self, serde_json::Error> {
                let mut de = serde_json::Deserializer::from_slice(bytes);
                $def::deserialize(&mut de)
            }

            fn csv_header() -> Vec<String> {
                let mut out = Vec::new();
                $(<$fty as Field>::columns(stringify!($field), $unit, &mut out);)*
                out
            }

            fn csv_row(&self, out: &mut Vec<String>) {
                $(Field::cells(&self.$field, out);)*
            }
        }
    };
}

payload! {
    Truth = "Truth", TruthDef,
    "True state of one airframe (plant). Frames: NED inertial {I} (z down, heights negative), body {B} x forward, y right, z down.",
    {
        frame: u64 => "", "motion-capture frame number";
        time_s: f64 => "s", "simulation time of the frame";
        stamp_wall_ns: u64 => "ns", "CLOCK_MONOTONIC at publication";
        position_ned_m: [f64; 3] => "m", "position of the centre of mass, NED";
        velocity_ned_mps: [f64; 3] => "m/s", "inertial velocity, NED";
        attitude_wxyz: [f64; 4] => "", "attitude quaternion [w, x, y, z], body to NED";
        angular_velocity_body_radps: [f64; 3] => "rad/s", "angular velocity in the body frame";
        acceleration_ned_mps2: [f64; 3] => "m/s^2", "inertial acceleration, NED";
        thrust_n: f64 => "N", "thrust applied along -z_B";
        command_frame: u64 => "", "frame number of the last command applied";
        flags: u32 => "", "bits: 1 on ground, 2 armed, 4 failsafe, 8 landed, 16 command stale";
    }
    reserved: [u8; 4]
}

payload! {
    Pose = "Pose", PoseDef,
    "One rigid body as the motion capture sees it (noisy), NED.",
    {
        frame: u64 => "", "motion-capture frame number";
        time_s: f64 => "s", "simulation time of the frame";
        stamp_wall_ns: u64 => "ns", "CLOCK_MONOTONIC at publication";
        position_ned_m: [f64; 3] => "m", "measured position, NED";
        attitude_wxyz: [f64; 4] => "", "measured attitude quaternion [w, x, y, z], body to NED";
        velocity_ned_mps: [f64; 3] => "m/s", "measured velocity, NED (rates_valid only)";
        acceleration_ned_mps2: [f64; 3] => "m/s^2", "measured acceleration, NED (rates_valid only)";
        angular_velocity_body_radps: [f64; 3] => "rad/s", "measured body angular velocity (rates_valid only)";
        tracked: u8 => "", "1 when tracked in this frame, 0 on a dropout";
        rates_valid: u8 => "", "1 when the velocity, acceleration and rate fields carry measurements";
    }
    reserved: [u8; 6]
}

payload! {
    Command = "Command", CommandDef,
    "Actuation a brain asks of its plant.",
    {
        frame: u64 => "", "frame number of the pose this command answers";
        time_s: f64 => "s", "simulation time of that frame";
        stamp_wall_ns: u64 => "ns", "CLOCK_MONOTONIC at publication";
        thrust_n: f64 => "N", "collective thrust along -z_B";
        torque_body_nm: [f64; 3] => "N m", "body torque (mode 0)";
        body_rate_body_radps: [f64; 3] => "rad/s", "body angular-velocity setpoint (mode 1)";
        mode: u8 => "", "0 thrust + torque, 1 thrust + body rates, 2 disarm";
    }
    reserved: [u8; 7]
}

payload! {
    Reference = "Reference", ReferenceDef,
    "A follower's trajectory generator (paper eqs 3-6, 12, 17, 20, 34) and the reference handed to its tracking controller, NED.",
    {
        frame: u64 => "", "frame number of the leader pose it was computed from";
        time_s: f64 => "s", "simulation time of that frame";
        stamp_wall_ns: u64 => "ns", "CLOCK_MONOTONIC at publication";
        position_ned_m: [f64; 3] => "m", "virtual vehicle position, NED";
        heading_rad: f64 => "rad", "virtual vehicle heading psi_r, from north towards east";
        speed_mps: f64 => "m/s", "virtual vehicle forward speed u";
        yaw_rate_radps: f64 => "rad/s", "virtual vehicle yaw rate r";
        vertical_velocity_mps: f64 => "m/s", "virtual vehicle vertical velocity (NED z, down positive)";
        ref_position_ned_m: [f64; 3] => "m", "reference position for the tracking controller, NED";
        ref_velocity_ned_mps: [f64; 3] => "m/s", "reference velocity, NED";
        ref_acceleration_ned_mps2: [f64; 3] => "m/s^2", "reference acceleration, NED";
        e1_m: [f64; 2] => "m", "horizontal formation error e1, eq. 7, virtual vehicle frame";
        e2: [f64; 2] => "m", "backstepping error e2, eq. 12";
        xi: [f64; 2] => "m s", "integral state xi, eq. 17";
        psi_r_rad: f64 => "rad", "generator heading psi_r";
        e_z_m: f64 => "m", "vertical error e_z, eq. 34, NED z";
        generator_on: u8 => "", "1 when the generator runs (after the trigger, eq. 35)";
    }
    reserved: [u8; 7]
}

payload! {
    Status = "Status", StatusDef,
    "A brain's health and progress.",
    {
        frame: u64 => "", "frame number of the last pose processed";
        time_s: f64 => "s", "simulation time of that frame";
        stamp_wall_ns: u64 => "ns", "CLOCK_MONOTONIC at publication";
        start_error_m: f64 => "m", "distance to its initial reference (input of the trigger, eq. 35)";
        tracking_error_m: f64 => "m", "distance between its pose and its tracking reference";
        formation_error_m: f64 => "m", "norm of its formation error (e1, e_z); 0 for a leader";
        frames_received: u64 => "", "poses accepted";
        frames_rejected: u64 => "", "poses rejected";
        frames_late: u64 => "", "poses that arrived too late";
        frames_missed: u64 => "", "frames without a pose";
        start_position_ned_m: [f64; 3] => "m", "start of its reference, NED (has_start only)";
        start_heading_rad: f64 => "rad", "heading of that start reference";
        heading_rad: f64 => "rad", "heading of its reference now";
        state: u8 => "", "0 waiting, 1 ready, 2 formation, 3 hold, 4 rejoin, 5 landing, 6 failed, 7 leading (a successor after a hand-over)";
        role: u8 => "", "0 leader, 1 follower";
        formation_started: u8 => "", "1 once the trigger (eq. 35) has fired";
        has_start: u8 => "", "1 when start_position_ned_m is valid";
    }
    reserved: [u8; 4]
}

payload! {
    Tick = "Tick", TickDef,
    "The motion-capture clock: one tick per frame.",
    {
        frame: u64 => "", "motion-capture frame number just published";
        time_s: f64 => "s", "simulation time t_k of the frame";
        stamp_wall_ns: u64 => "ns", "CLOCK_MONOTONIC at publication";
        dt_s: f64 => "s", "time to the next frame";
        lockstep: u8 => "", "1 in lockstep mode, 0 in real time";
    }
    reserved: [u8; 7]
}

/// The JSON form of a [`FaultEvent`]: its fields, with the vehicle's name as a string.
#[derive(Serialize, Deserialize)]
struct FaultEventJson {
    frame: u64,
    time_s: f64,
    stamp_wall_ns: u64,
    value: f64,
    index: u32,
    span_frames: u32,
    action: u8,
    target: u8,
    phase: u8,
    vehicle: String,
}

/// (field, JSON type, unit, description) of a [`FaultEvent`], in CSV order.
const FAULT_FIELDS: [(&str, &str, &str, &str); 10] = [
    (
        "frame",
        "integer",
        "",
        "motion-capture frame at which it happened",
    ),
    ("time_s", "number", "s", "simulation time of that frame"),
    (
        "stamp_wall_ns",
        "integer",
        "ns",
        "CLOCK_MONOTONIC at publication",
    ),
    (
        "value",
        "number",
        "",
        "noise: sigma [m]; latency: frames; flood: commands per frame; else 0",
    ),
    (
        "index",
        "integer",
        "",
        "index in the scenario's [[faults]]; 4294967295 for a live injection",
    ),
    (
        "span_frames",
        "integer",
        "",
        "frames it lasts from frame (0: no span)",
    ),
    (
        "action",
        "integer",
        "",
        "0 kill, 1 term, 2 freeze, 3 untracked, 4 noise, 5 latency, 6 flood, 7 nan",
    ),
    (
        "target",
        "integer",
        "",
        "0 brain, 1 plant, 2 mocap, 3 recorder, 4 a vehicle's topics",
    ),
    (
        "phase",
        "integer",
        "",
        "0 applied, 1 ended, 2 restarted, 3 requested (echelon inject to the launcher)",
    ),
    (
        "vehicle",
        "string",
        "",
        "the target's vehicle (empty for the mocap and the recorder)",
    ),
];

impl Payload for FaultEvent {
    const DESCRIPTION: &'static str = "A fault the launcher or echelon inject applied, ended or restarted (echelon_core::faults).";

    fn json_schema() -> Value {
        let mut properties = serde_json::Map::new();
        for (name, ty, unit, doc) in FAULT_FIELDS {
            let description = if unit.is_empty() {
                doc.to_string()
            } else {
                format!("{doc} [{unit}]")
            };
            let mut p = json!({ "type": ty, "description": description });
            if ty == "integer" {
                p["minimum"] = json!(0);
            }
            properties.insert(name.to_string(), p);
        }
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": <FaultEvent as Message>::TYPE_NAME,
            "description": Self::DESCRIPTION,
            "type": "object",
            "properties": properties,
            "required": FAULT_FIELDS.iter().map(|f| f.0).collect::<Vec<_>>(),
        })
    }

    fn to_json(&self) -> Vec<u8> {
        let j = FaultEventJson {
            frame: self.frame,
            time_s: self.time_s,
            stamp_wall_ns: self.stamp_wall_ns,
            value: self.value,
            index: self.index,
            span_frames: self.span_frames,
            action: self.action,
            target: self.target,
            phase: self.phase,
            vehicle: {
                let n = self.vehicle.iter().position(|b| *b == 0).unwrap_or(32);
                String::from_utf8_lossy(&self.vehicle[..n]).into_owned()
            },
        };
        serde_json::to_vec(&j).unwrap_or_default()
    }

    fn from_json(bytes: &[u8]) -> Result<Self, serde_json::Error> {
        let j: FaultEventJson = serde_json::from_slice(bytes)?;
        let mut vehicle = [0u8; 32];
        if j.vehicle.len() > 32 {
            return Err(serde::de::Error::custom(format!(
                "vehicle name {:?} is longer than 32 bytes",
                j.vehicle
            )));
        }
        vehicle[..j.vehicle.len()].copy_from_slice(j.vehicle.as_bytes());
        Ok(FaultEvent {
            frame: j.frame,
            time_s: j.time_s,
            stamp_wall_ns: j.stamp_wall_ns,
            value: j.value,
            index: j.index,
            span_frames: j.span_frames,
            action: j.action,
            target: j.target,
            phase: j.phase,
            reserved: [0; 5],
            vehicle,
        })
    }

    fn csv_header() -> Vec<String> {
        FAULT_FIELDS
            .iter()
            .map(|(name, _, unit, _)| column(name, unit))
            .collect()
    }

    fn csv_row(&self, out: &mut Vec<String>) {
        let n = self.vehicle.iter().position(|b| *b == 0).unwrap_or(32);
        out.extend([
            self.frame.to_string(),
            float_cell(self.time_s),
            self.stamp_wall_ns.to_string(),
            float_cell(self.value),
            self.index.to_string(),
            self.span_frames.to_string(),
            self.action.to_string(),
            self.target.to_string(),
            self.phase.to_string(),
            String::from_utf8_lossy(&self.vehicle[..n]).into_owned(),
        ]);
    }
}

/// The schema name of a topic kind's payload.
pub fn schema_name(kind: TopicKind) -> &'static str {
    match kind {
        TopicKind::Truth => Truth::SCHEMA_NAME,
        TopicKind::Pose => Pose::SCHEMA_NAME,
        TopicKind::Cmd => Command::SCHEMA_NAME,
        TopicKind::Reference => Reference::SCHEMA_NAME,
        TopicKind::Status => Status::SCHEMA_NAME,
        TopicKind::Frame => Tick::SCHEMA_NAME,
        TopicKind::Fault => FaultEvent::SCHEMA_NAME,
    }
}

/// The JSON Schema of a topic kind's payload.
pub fn json_schema(kind: TopicKind) -> Value {
    match kind {
        TopicKind::Truth => Truth::json_schema(),
        TopicKind::Pose => Pose::json_schema(),
        TopicKind::Cmd => Command::json_schema(),
        TopicKind::Reference => Reference::json_schema(),
        TopicKind::Status => Status::json_schema(),
        TopicKind::Frame => Tick::json_schema(),
        TopicKind::Fault => FaultEvent::json_schema(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_schemas_agree() {
        let mut r = Reference {
            frame: 9,
            time_s: 0.18,
            generator_on: 1,
            ..Reference::default()
        };
        r.e1_m = [0.1, -0.2];
        r.ref_position_ned_m = [1.0 / 3.0, 2.0, -1.6];
        let back = Reference::from_json(&r.to_json()).ok();
        assert_eq!(back, Some(r));
        for kind in TopicKind::ALL {
            let schema = json_schema(kind);
            let props = schema["properties"].as_object().map(|m| m.len());
            assert!(props.is_some_and(|n| n >= 5), "{kind}");
        }
        // every serialised key is in the schema
        let v: Value = serde_json::from_slice(&Status::default().to_json()).unwrap_or_default();
        let schema = Status::json_schema();
        for key in v.as_object().into_iter().flat_map(|m| m.keys()) {
            assert!(schema["properties"].get(key).is_some(), "{key}");
        }
        let mut row = Vec::new();
        Tick::default().csv_row(&mut row);
        assert_eq!(row.len(), Tick::csv_header().len());
        let mut row = Vec::new();
        r.csv_row(&mut row);
        assert_eq!(row.len(), Reference::csv_header().len());
        assert_eq!(row[0], "9");
    }
}
