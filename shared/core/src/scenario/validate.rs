//! Validation: every check a scenario passes before anything flies ([`Scenario::validate`]),
//! each refusal a [`ScenarioError`] naming the field, the value and the check's
//! [`ScenarioErrorKind`].

use super::error::err;
use super::*;
use crate::supervision::ProcessKind;
use ScenarioErrorKind as K;

fn check_name(field: &str, name: &str) -> Result<(), ScenarioError> {
    validate_name(name).map_err(|e| ScenarioError::caused_by(K::BadName, field, e))
}

fn finite(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(err(
            K::NonFinite,
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(err(
            K::NonPositive,
            field,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

/// A Zenoh TCP endpoint as the bridge takes it: `tcp/ADDRESS:PORT`, the port a number.
fn tcp_endpoint(field: &str, endpoint: &str) -> Result<(), ScenarioError> {
    let bad = |why: &str| {
        err(
            K::BadEndpoint,
            field,
            format!("{endpoint:?} {why} (expected tcp/ADDRESS:PORT, e.g. tcp/10.0.0.2:7447)"),
        )
    };
    let rest = endpoint
        .strip_prefix("tcp/")
        .ok_or_else(|| bad("is not a TCP endpoint"))?;
    let (address, port) = rest.rsplit_once(':').ok_or_else(|| bad("has no port"))?;
    if address.is_empty() {
        return Err(bad("has no address"));
    }
    port.parse::<u16>()
        .map_err(|_| bad("has a port that is not a number from 0 to 65535"))?;
    Ok(())
}

impl Scenario {
    /// Validates the scenario into the type every configuration is made from.
    pub fn validated(self) -> Result<ValidScenario, ScenarioError> {
        let warnings = self.validate()?;
        Ok(ValidScenario::new(self, warnings))
    }

    /// Validates what a motion-capture emulator started without a scenario needs: every
    /// swarm-wide field (the mocap, the plant rate, the formation, the defaults), and vehicles
    /// only if there are any.
    pub fn validated_swarm(self) -> Result<ValidScenario, ScenarioError> {
        let warnings = self.check(false)?;
        Ok(ValidScenario::new(self, warnings))
    }

    /// Every check of the module doc. Returns the warnings of Section 2.3 that are not errors
    /// (the no-inversion bound (31)). To fly a scenario, use [`Scenario::validated`], which
    /// runs these checks and returns the only type configurations are made from.
    pub fn validate(&self) -> Result<Vec<String>, ScenarioError> {
        self.check(true)
    }

    fn check(&self, need_vehicles: bool) -> Result<Vec<String>, ScenarioError> {
        let mut warnings = Vec::new();
        check_name("name", &self.name)?;
        positive("duration_s", self.duration_s)?;
        self.validate_mocap()?;
        let f = &self.formation;
        positive("formation.trigger_e_max_m", f.trigger_e_max_m)?;
        positive("formation.path_resume_max_m", f.path_resume_max_m)?;
        positive("formation.recovered_within_m", f.recovered_within_m)?;
        positive(
            "formation.min_initial_separation_m",
            f.min_initial_separation_m,
        )?;
        if !(f.settle_s.is_finite() && f.settle_s >= 0.0) {
            return Err(err(
                K::OutOfRange,
                "formation.settle_s",
                format!("must be >= 0, got {}", f.settle_s),
            ));
        }
        f.hold
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadHold, "formation.hold", e))?;
        if f.leader_lost_frames == 0 {
            return Err(err(
                K::NonPositive,
                "formation.leader_lost_frames",
                "must be >= 1, got 0",
            ));
        }
        self.validate_settings("defaults", &self.defaults)?;
        self.validate_supervision()?;
        if need_vehicles && self.vehicles.is_empty() {
            return Err(err(
                K::NoVehicles,
                "vehicles",
                "a scenario needs at least one vehicle",
            ));
        }
        let mut names = HashSet::new();
        for (i, e) in self.external.iter().enumerate() {
            check_name(&format!("external[{i}].name"), &e.name)?;
            if !names.insert(e.name.as_str()) {
                return Err(err(
                    K::DuplicateName,
                    format!("external[{i}].name"),
                    format!("duplicate vehicle name {:?}", e.name),
                ));
            }
            if let Some(d) = e.offset_m {
                for (k, x) in d.iter().enumerate() {
                    finite(&format!("external[{i}].offset_m[{k}]"), *x)?;
                }
            }
        }
        self.validate_hosts()?;
        for (i, v) in self.vehicles.iter().enumerate() {
            self.validate_vehicle(i, v, &mut names)?;
        }
        // Cycles: every chain of leaders must end at a path leader (or an external vehicle).
        let leaders = self.leaders();
        for (i, v) in self.vehicles.iter().enumerate() {
            let mut seen = vec![v.name.as_str()];
            let mut cur = v.name.as_str();
            while let Some(l) = leaders.get(cur) {
                if seen.contains(l) {
                    seen.push(l);
                    return Err(err(
                        K::Cycle,
                        format!("vehicles[{i}].leader"),
                        format!("cycle in the leader graph: {}", seen.join(" -> ")),
                    ));
                }
                seen.push(l);
                cur = l;
            }
        }
        // Lemma 2 and (31) for followers of path leaders.
        for (i, v) in self.vehicles.iter().enumerate() {
            let (Some(l), Some(d)) = (&v.leader, v.offset_m) else {
                continue;
            };
            let Some(kappa) = self.path_curvature_of(l) else {
                continue;
            };
            for w in check_conditions(&FormationOffset::from(d), kappa) {
                match w {
                    GeneratorWarning::CurvatureTooHigh { .. } => {
                        return Err(err(
                            K::CurvatureBound,
                            format!("vehicles[{i}].offset_m[0]"),
                            format!(
                                "{w} (leader {l:?}'s path has maximum curvature {kappa:.4} 1/m)"
                            ),
                        ));
                    }
                    GeneratorWarning::InversionPossible { .. } => {
                        warnings.push(format!("vehicles[{i}] ({}): {w}", v.name));
                    }
                }
            }
        }
        self.validate_handover()?;
        // Initial states on top of each other.
        let min = self.formation.min_initial_separation_m;
        for (i, a) in self.vehicles.iter().enumerate() {
            for b in self.vehicles.iter().skip(i + 1) {
                let d = (Vector3::from(a.initial_position_m) - Vector3::from(b.initial_position_m))
                    .norm();
                if d < min {
                    return Err(err(
                        K::TooClose,
                        format!("vehicles[{i}].initial_position_m"),
                        format!(
                            "{:?} starts {d:.3} m from {:?}, closer than formation.min_initial_separation_m = {min}",
                            a.name, b.name
                        ),
                    ));
                }
            }
        }
        self.validate_faults()?;
        Ok(warnings)
    }

    /// The emulated motion capture and the plant rate it divides.
    fn validate_mocap(&self) -> Result<(), ScenarioError> {
        let rate = self.mocap.rate_hz;
        finite("mocap.rate_hz", rate)?;
        if !(rate > 0.0 && rate <= 1000.0) {
            return Err(err(
                K::OutOfRange,
                "mocap.rate_hz",
                format!("must be in (0, 1000], got {rate}"),
            ));
        }
        for (name, sigma) in self.mocap.model.sigmas() {
            let field = format!("mocap.model.{name}");
            finite(&field, sigma)?;
            if sigma < 0.0 {
                return Err(err(
                    K::OutOfRange,
                    field,
                    format!("must be finite and >= 0, got {sigma}"),
                ));
            }
        }
        let p = self.mocap.dropout_probability;
        finite("mocap.dropout_probability", p)?;
        if !(0.0..1.0).contains(&p) {
            return Err(err(
                K::OutOfRange,
                "mocap.dropout_probability",
                format!("must be in [0, 1), got {p}"),
            ));
        }
        finite("plant_rate_hz", self.plant_rate_hz)?;
        let ratio = self.plant_rate_hz / rate;
        if !(ratio >= 1.0 && (ratio - ratio.round()).abs() < 1e-9) {
            return Err(err(
                K::RateMismatch,
                "plant_rate_hz",
                format!(
                    "plant_rate_hz = {} is not a whole multiple of mocap.rate_hz = {rate}",
                    self.plant_rate_hz
                ),
            ));
        }
        Ok(())
    }

    /// One vehicle's own fields (`names` holds the names seen so far).
    /// `[[hosts]]`: valid, distinct names; endpoints of the form the bridge takes.
    fn validate_hosts(&self) -> Result<(), ScenarioError> {
        let mut seen = HashSet::new();
        for (i, h) in self.hosts.iter().enumerate() {
            check_name(&format!("hosts[{i}].name"), &h.name)?;
            if !seen.insert(h.name.as_str()) {
                return Err(err(
                    K::DuplicateName,
                    format!("hosts[{i}].name"),
                    format!("duplicate host name {:?}", h.name),
                ));
            }
            tcp_endpoint(&format!("hosts[{i}].endpoint"), &h.endpoint)?;
            if let Some(l) = &h.listen {
                tcp_endpoint(&format!("hosts[{i}].listen"), l)?;
            }
        }
        Ok(())
    }

    fn validate_vehicle<'a>(
        &self,
        i: usize,
        v: &'a VehicleConfig,
        names: &mut HashSet<&'a str>,
    ) -> Result<(), ScenarioError> {
        let at = |f: &str| format!("vehicles[{i}].{f}");
        check_name(&at("name"), &v.name)?;
        if let Some(h) = &v.host
            && self.host(h).is_none()
        {
            let known: Vec<&str> = self.hosts.iter().map(|h| h.name.as_str()).collect();
            return Err(err(
                K::UnknownHost,
                at("host"),
                if known.is_empty() {
                    format!("{h:?} names no host: the scenario has no [[hosts]]")
                } else {
                    format!("{h:?} names no host of [[hosts]] ({})", known.join(", "))
                },
            ));
        }
        if !names.insert(v.name.as_str()) {
            return Err(err(
                K::DuplicateName,
                at("name"),
                format!("duplicate vehicle name {:?}", v.name),
            ));
        }
        for (k, x) in v.initial_position_m.iter().enumerate() {
            finite(&at(&format!("initial_position_m[{k}]")), *x)?;
        }
        if v.initial_position_m[2] > 0.0 {
            return Err(err(
                K::UnderFloor,
                at("initial_position_m[2]"),
                format!(
                    "z = {} is under the floor (NED: z is down, heights are negative)",
                    v.initial_position_m[2]
                ),
            ));
        }
        for (k, x) in v.initial_attitude_rpy_rad.iter().enumerate() {
            finite(&at(&format!("initial_attitude_rpy_rad[{k}]")), *x)?;
        }
        if let Some(cmd) = &v.brain_command {
            match cmd.first() {
                None => {
                    return Err(err(
                        K::BadCommand,
                        at("brain_command"),
                        "an external brain's command needs a program: [\"python3\", \"brain.py\"], not []",
                    ));
                }
                Some(p) if p.trim().is_empty() => {
                    return Err(err(
                        K::BadCommand,
                        at("brain_command[0]"),
                        format!("the program of an external brain's command is empty ({p:?})"),
                    ));
                }
                Some(_) => {}
            }
            if let Some(k) = cmd.iter().position(|a| a.contains('\0')) {
                return Err(err(
                    K::BadCommand,
                    at(&format!("brain_command[{k}]")),
                    format!("{:?} holds a NUL byte", cmd[k]),
                ));
            }
        }
        match (&v.path, &v.leader) {
            (Some(_), Some(_)) => {
                return Err(err(
                    K::BadRole,
                    at("leader"),
                    format!(
                        "vehicle {:?} has both a path and a leader; a leader has a path, a \
                         follower a leader",
                        v.name
                    ),
                ));
            }
            (None, None) => {
                return Err(err(
                    K::BadRole,
                    at("path"),
                    format!("vehicle {:?} has neither a path nor a leader", v.name),
                ));
            }
            (Some(path), None) => {
                path.build()
                    .map_err(|e| ScenarioError::caused_by(K::BadPath, at("path"), e))?;
                if v.offset_m.is_some() {
                    return Err(err(K::BadRole, at("offset_m"), "a leader has no offset"));
                }
            }
            (None, Some(l)) => {
                check_name(&at("leader"), l)?;
                if l == &v.name {
                    return Err(err(
                        K::Cycle,
                        at("leader"),
                        format!("vehicle {:?} cannot lead itself", v.name),
                    ));
                }
                if !self.knows(l) {
                    return Err(err(
                        K::UnknownLeader,
                        at("leader"),
                        format!(
                            "leader {l:?} of {:?} is not a vehicle of this scenario",
                            v.name
                        ),
                    ));
                }
                let d = v.offset_m.ok_or_else(|| {
                    err(
                        K::MissingField,
                        at("offset_m"),
                        format!("follower {:?} needs offset_m = [dx, dy, dz]", v.name),
                    )
                })?;
                for (k, x) in d.iter().enumerate() {
                    finite(&at(&format!("offset_m[{k}]")), *x)?;
                }
                if d[0] == 0.0 {
                    return Err(err(
                        K::SingularOffset,
                        at("offset_m[0]"),
                        "d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x",
                    ));
                }
            }
        }
        self.validate_settings(&format!("vehicles[{i}]"), &self.settings_of(v))
    }

    /// The maximum horizontal curvature of vehicle `name`'s path, if it is a path leader.
    fn path_curvature_of(&self, name: &str) -> Option<f64> {
        let path = self.vehicle(name)?.path.as_ref()?;
        Some(path.build().ok()?.max_horizontal_curvature_per_m())
    }

    /// `successor` and `handover` (module doc).
    fn validate_handover(&self) -> Result<(), ScenarioError> {
        let named = self
            .vehicles
            .iter()
            .map(|v| (v.name.as_str(), v.successor.as_deref(), "vehicles"))
            .enumerate()
            .chain(
                self.external
                    .iter()
                    .map(|v| (v.name.as_str(), v.successor.as_deref(), "external"))
                    .enumerate(),
            );
        for (i, (name, successor, list)) in named {
            let Some(s) = successor else { continue };
            let at = format!("{list}[{i}].successor");
            check_name(&at, s)?;
            if s == name {
                return Err(err(
                    K::BadSuccessor,
                    at,
                    format!(
                        "successor {s:?} of {name:?} is the leader itself; name one of its direct followers"
                    ),
                ));
            }
            if self.external_vehicle(s).is_some() {
                continue; // nothing is known of it
            }
            let Some(sv) = self.vehicle(s) else {
                return Err(err(
                    K::BadSuccessor,
                    at,
                    format!("successor {s:?} of {name:?} is not a vehicle of this scenario"),
                ));
            };
            if sv.leader.as_deref() != Some(name) {
                return Err(err(
                    K::BadSuccessor,
                    at,
                    format!(
                        "successor {s:?} of {name:?} is not a direct follower of it (its leader is {})",
                        sv.leader
                            .as_deref()
                            .map_or("none: it has a path".to_string(), |l| format!("{l:?}"))
                    ),
                ));
            }
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            let successor = v.leader.as_deref().and_then(|l| self.successor_of(l));
            let explicit = v.handover.is_some();
            if explicit && successor.is_none() {
                return Err(err(
                    K::BadHandover,
                    format!("vehicles[{i}].handover"),
                    format!(
                        "{:?} has a hand-over offset but its leader has no successor to follow",
                        v.name
                    ),
                ));
            }
            if explicit && successor == Some(v.name.as_str()) {
                return Err(err(
                    K::BadHandover,
                    format!("vehicles[{i}].handover"),
                    format!(
                        "{:?} is its leader's successor: it leads, it has no hand-over offset to follow",
                        v.name
                    ),
                ));
            }
            if let Some(h) = &v.handover {
                for (name, x) in [("d_x", Some(h.d_x)), ("d_y", Some(h.d_y)), ("d_z", h.d_z)] {
                    if let Some(x) = x {
                        finite(&format!("vehicles[{i}].handover.{name}"), x)?;
                    }
                }
            }
            if let Some(s) = successor
                && s != v.name
                && !explicit
                && self.offset_of(s).is_none()
            {
                return Err(err(
                    K::BadHandover,
                    format!("vehicles[{i}].handover"),
                    format!(
                        "{:?} follows {s:?} after a hand-over, but nothing says where: {s:?} flies outside this scenario; give a hand-over offset",
                        v.name
                    ),
                ));
            }
            let Some(Handover::Rejoin { offset, .. }) = self.handover_of(&v.name) else {
                continue;
            };
            let field = if explicit {
                format!("vehicles[{i}].handover.d_x")
            } else {
                format!("vehicles[{i}].offset_m[0]")
            };
            if offset.dx_m == 0.0 {
                return Err(err(
                    K::SingularOffset,
                    field,
                    "hand-over d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x",
                ));
            }
            let Some(l) = v.leader.as_deref() else {
                continue;
            };
            let Some(kappa) = self.path_curvature_of(l) else {
                continue;
            };
            for w in check_conditions(&offset, kappa) {
                if let GeneratorWarning::CurvatureTooHigh { .. } = w {
                    return Err(err(
                        K::CurvatureBound,
                        field,
                        format!(
                            "hand-over offset d_x = {}: {w} (the successor flies on along {l:?}'s path, maximum curvature {kappa:.4} 1/m)",
                            offset.dx_m
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// `[supervision]`, its kinds' tables and every vehicle's `supervision`.
    fn validate_supervision(&self) -> Result<(), ScenarioError> {
        let s = &self.supervision;
        let at_least = |field: &str, v: f64, min: f64, why: &str| {
            finite(field, v)?;
            if v >= min {
                Ok(())
            } else {
                Err(err(
                    K::OutOfRange,
                    field,
                    format!("must be >= {min}{why}, got {v}"),
                ))
            }
        };
        at_least("supervision.backoff_s", s.backoff_s, 0.0, "")?;
        at_least("supervision.max_backoff_s", s.max_backoff_s, 0.0, "")?;
        at_least(
            "supervision.stall_timeout_s",
            s.stall_timeout_s,
            1.0,
            " s (a loaded machine can pause a lockstep swarm for a second)",
        )?;
        let overrides = ProcessKind::ALL
            .iter()
            .filter_map(|k| {
                s.of_kind(*k)
                    .map(|o| (format!("supervision.{}", k.as_str()), o))
            })
            .chain(self.vehicles.iter().enumerate().filter_map(|(i, v)| {
                v.supervision
                    .as_ref()
                    .map(|o| (format!("vehicles[{i}].supervision"), o))
            }));
        for (at, o) in overrides {
            if let Some(b) = o.backoff_s {
                at_least(&format!("{at}.backoff_s"), b, 0.0, "")?;
            }
        }
        Ok(())
    }

    fn validate_settings(&self, at: &str, s: &VehicleDefaults) -> Result<(), ScenarioError> {
        s.params
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadParams, format!("{at}.params"), e))?;
        s.tracking
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadGains, format!("{at}.tracking"), e))?;
        s.generator
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadGains, format!("{at}.generator"), e))?;
        s.estimator
            .build(self.mocap.rate_hz)
            .map_err(|e| ScenarioError::caused_by(K::BadEstimator, format!("{at}.estimator"), e))?;
        positive(
            &format!("{at}.own_state.disturbance_mps2_per_rthz"),
            s.own_state.disturbance_mps2_per_rthz,
        )?;
        let fs = &s.failsafe;
        for (name, v) in [
            ("command_timeout_s", fs.command_timeout_s),
            ("descent_speed_mps", fs.descent_speed_mps),
            ("level_gain_per_s", fs.level_gain_per_s),
            ("vertical_speed_gain_per_s", fs.vertical_speed_gain_per_s),
            ("rate_loop_gain_per_s", fs.rate_loop_gain_per_s),
        ] {
            positive(&format!("{at}.failsafe.{name}"), v)?;
        }
        Ok(())
    }
}
