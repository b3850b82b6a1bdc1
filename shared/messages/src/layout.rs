//! The memory layout of every payload, as data: type name, size, alignment and each field's
//! name, offset, size and element type, taken from the structs themselves
//! (`core::mem::offset_of!`, `size_of`), for programs in other languages that read the bus.
//!
//! [`layouts_json`] is committed as `shared/messages/layout.json`; a test fails when the structs
//! and the file differ (run it with `ECHELON_BLESS=1` to rewrite the file after an intended
//! change, and bump the changed type's `.vN`), and the Python package's tests check its `ctypes`
//! classes and numpy dtypes against the same file (`python/tests/test_layout.py`). Changing one
//! side alone fails a test.
//!
//! ```
//! use echelon_messages::layout::layouts;
//!
//! let pose = layouts().into_iter().find(|t| t.type_name == "echelon::Pose.v1").unwrap();
//! assert_eq!((pose.kind, pose.size, pose.align), ("pose", 160, 8));
//! let position = &pose.fields[3];
//! assert_eq!((position.name, position.offset, position.element, position.count), ("position_ned_m", 24, "f64", 3));
//! ```

use core::mem::{align_of, offset_of, size_of};

use crate::{
    BrainState, Command, CommandMode, FaultEvent, Message, Pose, Reference, Role, Status, Tick,
    Truth,
};

/// One field of a payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldLayout {
    /// Its name in the Rust struct (and in every other language's definition).
    pub name: &'static str,
    /// Its offset from the start of the payload, bytes.
    pub offset: usize,
    /// Its size, bytes (`count` times the element's size).
    pub size: usize,
    /// Its element type: `u8`, `u32`, `u64` or `f64`.
    pub element: &'static str,
    /// Elements: 1 for a scalar, N for `[T; N]`.
    pub count: usize,
}

/// One payload's layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeLayout {
    /// The iceoryx2 type name, versioned (`echelon::Pose.v1`).
    pub type_name: &'static str,
    /// The topic kind it travels on (`pose`).
    pub kind: &'static str,
    /// `size_of`, bytes.
    pub size: usize,
    /// `align_of`, bytes.
    pub align: usize,
    /// Every field, in memory (offset) order.
    pub fields: Vec<FieldLayout>,
}

/// A field's element type: the scalars a payload holds.
trait Scalar {
    const NAME: &'static str;
}

impl Scalar for u8 {
    const NAME: &'static str = "u8";
}
impl Scalar for u32 {
    const NAME: &'static str = "u32";
}
impl Scalar for u64 {
    const NAME: &'static str = "u64";
}
impl Scalar for f64 {
    const NAME: &'static str = "f64";
}

/// A field's type: a scalar or an array of scalars.
trait FieldType {
    const ELEMENT: &'static str;
    const COUNT: usize;
}

macro_rules! scalar_field {
    ($($t:ty),*) => {$(
        impl FieldType for $t {
            const ELEMENT: &'static str = <$t as Scalar>::NAME;
            const COUNT: usize = 1;
        }
    )*};
}
scalar_field!(u8, u32, u64, f64);

impl<E: Scalar, const N: usize> FieldType for [E; N] {
    const ELEMENT: &'static str = E::NAME;
    const COUNT: usize = N;
}

/// Element, count and size of the field `get` reads (the type comes from the field itself).
fn describe<T, F: FieldType>(_get: fn(&T) -> &F) -> (&'static str, usize, usize) {
    (F::ELEMENT, F::COUNT, size_of::<F>())
}

/// The layout of `$ty`, listing every field (in any order; the layout has them in memory
/// order): the pattern in `exhaustive` does not compile when a field is missing from the list or
/// named wrongly.
macro_rules! layout_of {
    ($ty:ident { $($field:ident),* $(,)? }) => {{
        #[allow(dead_code)]
        fn exhaustive(v: &$ty) {
            let $ty { $($field: _),* } = v;
        }
        let mut fields = vec![$({
                let (element, count, size) = describe(|v: &$ty| &v.$field);
                FieldLayout {
                    name: stringify!($field),
                    offset: offset_of!($ty, $field),
                    size,
                    element,
                    count,
                }
            }),*];
        // In memory order, whatever the order of the list.
        fields.sort_by_key(|f: &FieldLayout| f.offset);
        TypeLayout {
            type_name: <$ty as Message>::TYPE_NAME,
            kind: <$ty as Message>::KIND.as_str(),
            size: size_of::<$ty>(),
            align: align_of::<$ty>(),
            fields,
        }
    }};
}

/// Every payload's layout, in the order of the crate's definitions.
pub fn layouts() -> Vec<TypeLayout> {
    vec![
        layout_of!(Truth {
            frame,
            time_s,
            stamp_wall_ns,
            position_ned_m,
            velocity_ned_mps,
            attitude_wxyz,
            angular_velocity_body_radps,
            acceleration_ned_mps2,
            thrust_n,
            command_frame,
            flags,
            reserved,
        }),
        layout_of!(Pose {
            frame,
            time_s,
            stamp_wall_ns,
            position_ned_m,
            attitude_wxyz,
            velocity_ned_mps,
            acceleration_ned_mps2,
            angular_velocity_body_radps,
            tracked,
            rates_valid,
            reserved,
        }),
        layout_of!(Command {
            frame,
            time_s,
            stamp_wall_ns,
            thrust_n,
            torque_body_nm,
            body_rate_body_radps,
            mode,
            reserved,
        }),
        layout_of!(Reference {
            frame,
            time_s,
            stamp_wall_ns,
            position_ned_m,
            heading_rad,
            speed_mps,
            yaw_rate_radps,
            vertical_velocity_mps,
            ref_position_ned_m,
            ref_velocity_ned_mps,
            ref_acceleration_ned_mps2,
            e1_m,
            e2,
            xi,
            psi_r_rad,
            e_z_m,
            generator_on,
            reserved,
        }),
        layout_of!(Status {
            frame,
            time_s,
            stamp_wall_ns,
            start_error_m,
            tracking_error_m,
            formation_error_m,
            frames_received,
            frames_rejected,
            frames_late,
            frames_missed,
            start_position_ned_m,
            start_heading_rad,
            heading_rad,
            state,
            role,
            formation_started,
            has_start,
            reserved,
        }),
        layout_of!(Tick {
            frame,
            time_s,
            stamp_wall_ns,
            dt_s,
            lockstep,
            reserved,
        }),
        layout_of!(FaultEvent {
            frame,
            time_s,
            stamp_wall_ns,
            value,
            index,
            span_frames,
            action,
            target,
            phase,
            reserved,
            vehicle,
        }),
    ]
}

/// The byte values of the payloads' enums and flags: `(enum, [(variant, value)])`.
pub fn enums() -> Vec<(&'static str, Vec<(String, u32)>)> {
    let named = |decode: &dyn Fn(u8) -> Option<String>| -> Vec<(String, u32)> {
        (0..=u8::MAX)
            .filter_map(|v| decode(v).map(|n| (n, u32::from(v))))
            .collect()
    };
    vec![
        (
            "BrainState",
            named(&|v| BrainState::try_from(v).ok().map(|s| format!("{s:?}"))),
        ),
        (
            "Role",
            named(&|v| Role::try_from(v).ok().map(|s| format!("{s:?}"))),
        ),
        (
            "CommandMode",
            named(&|v| CommandMode::try_from(v).ok().map(|s| format!("{s:?}"))),
        ),
        (
            "TruthFlag",
            vec![
                ("ON_GROUND".into(), Truth::ON_GROUND),
                ("ARMED".into(), Truth::ARMED),
                ("FAILSAFE".into(), Truth::FAILSAFE),
                ("LANDED".into(), Truth::LANDED),
                ("COMMAND_STALE".into(), Truth::COMMAND_STALE),
            ],
        ),
    ]
}

/// [`layouts`] and [`enums`] as JSON, one field per line (the text of
/// `shared/messages/layout.json`).
pub fn layouts_json() -> String {
    let mut out = String::from("{\n  \"format\": 1,\n  \"types\": [\n");
    let types = layouts();
    for (i, t) in types.iter().enumerate() {
        out += &format!(
            "    {{\n      \"type_name\": \"{}\",\n      \"kind\": \"{}\",\n      \"size\": {},\n      \"align\": {},\n      \"fields\": [\n",
            t.type_name, t.kind, t.size, t.align
        );
        for (j, f) in t.fields.iter().enumerate() {
            let sep = if j + 1 < t.fields.len() { "," } else { "" };
            out += &format!(
                "        {{\"name\": \"{}\", \"offset\": {}, \"size\": {}, \"element\": \"{}\", \"count\": {}}}{sep}\n",
                f.name, f.offset, f.size, f.element, f.count
            );
        }
        let sep = if i + 1 < types.len() { "," } else { "" };
        out += &format!("      ]\n    }}{sep}\n");
    }
    out += "  ],\n  \"enums\": {\n";
    let enums = enums();
    for (i, (name, values)) in enums.iter().enumerate() {
        let body: Vec<String> = values
            .iter()
            .map(|(n, v)| format!("\"{n}\": {v}"))
            .collect();
        let sep = if i + 1 < enums.len() { "," } else { "" };
        out += &format!("    \"{name}\": {{{}}}{sep}\n", body.join(", "));
    }
    out += "  }\n}\n";
    out
}

/// A 64-bit fingerprint of a payload's layout (type name, size, alignment and every field's
/// name, offset, size, element and count; FNV-1a of their text), for a receiver that gets bytes
/// from another build (the Zenoh bridge): equal fingerprints, equal layouts. `None` for a type
/// name that is not a payload of this build.
///
/// ```
/// use echelon_messages::layout::fingerprint;
///
/// assert!(fingerprint("echelon::Pose.v1").is_some());
/// assert_ne!(fingerprint("echelon::Pose.v1"), fingerprint("echelon::Truth.v1"));
/// assert_eq!(fingerprint("echelon::Pose.v0"), None);
/// ```
pub fn fingerprint(type_name: &str) -> Option<u64> {
    // Computed once per process: a receiver asks for every sample it checks.
    static ALL: std::sync::OnceLock<Vec<(&'static str, u64)>> = std::sync::OnceLock::new();
    ALL.get_or_init(|| {
        layouts()
            .iter()
            .map(|t| (t.type_name, fingerprint_of(t)))
            .collect()
    })
    .iter()
    .find(|(name, _)| *name == type_name)
    .map(|(_, h)| *h)
}

/// FNV-1a of a layout's text (see [`fingerprint`]).
fn fingerprint_of(layout: &TypeLayout) -> u64 {
    let mut text = format!("{} {} {}", layout.type_name, layout.size, layout.align);
    for f in &layout.fields {
        text += &format!(
            ";{} {} {} {} {}",
            f.name, f.offset, f.size, f.element, f.count
        );
    }
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed file, next to the crate's manifest.
    fn golden_path() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("layout.json")
    }

    #[test]
    fn fields_tile_each_payload_without_padding() {
        for t in layouts() {
            let mut offset = 0;
            for f in &t.fields {
                assert_eq!(
                    f.offset, offset,
                    "{}.{}: padding before it",
                    t.type_name, f.name
                );
                offset += f.size;
            }
            assert_eq!(offset, t.size, "{}: padding at the end", t.type_name);
            assert!(t.type_name.rsplit_once(".v").is_some(), "{}", t.type_name);
        }
    }

    /// The committed `layout.json` is what the structs give. An intended change: bump the type
    /// name's `.vN`, rewrite the file with `ECHELON_BLESS=1`, and change the Python package's
    /// definitions to match (its tests check them against the file).
    #[test]
    fn the_committed_layout_file_is_the_structs_layout() {
        let path = golden_path();
        let generated = layouts_json();
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        if committed == generated {
            return;
        }
        if std::env::var_os("ECHELON_BLESS").is_some_and(|v| v == "1") {
            std::fs::write(&path, &generated).expect("writing layout.json");
            eprintln!("rewrote {}", path.display());
            return;
        }
        let first = committed
            .lines()
            .zip(generated.lines())
            .enumerate()
            .find(|(_, (a, b))| a != b)
            .map(|(i, (a, b))| format!("line {}: file {a:?}, structs {b:?}", i + 1))
            .unwrap_or_else(|| "one is longer".into());
        panic!(
            "{} differs from the payload structs' layout ({first}). If the change is intended, \
             bump the changed type's .vN, rewrite the file with `ECHELON_BLESS=1 cargo test -p \
             echelon-messages layout` and change python/echelon/messages.py to match \
             (python/tests/test_layout.py checks it against the file)",
            path.display()
        );
    }
}
