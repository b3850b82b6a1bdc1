//! Command-line pieces shared by the binaries, and [`FlagScenario`]: how a process turns its
//! flags into the fields of its scenario, so that one validation speaks for both.

use crate::exit::RunError;
use echelon_core::names::validate_name;
use echelon_core::scenario::{
    ClockMode, ExternalVehicle, Scenario, ScenarioError, ValidScenario, VehicleConfig,
};

/// Arguments every process takes.
#[derive(Debug, Clone, clap::Args)]
pub struct SwarmArgs {
    /// Name of the swarm: every process of one formation uses the same name, which selects its own
    /// iceoryx2 namespace (two swarms never see each other). ASCII letters, digits, '-', '_'.
    #[arg(long, default_value = "echelon")]
    pub swarm: String,
    /// Clock mode: "real-time" (the lab: 50 Hz on the wall clock) or "lockstep" (driven by sim
    /// time, as fast as the processes go, reproducible). Default: the scenario's, else real-time.
    #[arg(long, value_parser = parse_clock)]
    pub clock: Option<ClockMode>,
    /// Scenario TOML file, or the name of a built-in scenario (section-4, section-3-3,
    /// cascade-15); with --vehicle, the process takes its settings from it.
    #[arg(long)]
    pub scenario: Option<String>,
}

impl SwarmArgs {
    /// Checks the swarm name.
    pub fn validate(&self) -> Result<(), RunError> {
        validate_name(&self.swarm).map_err(|e| RunError::Usage(format!("--swarm: {e}")))
    }

    /// The clock mode: the flag, else the scenario's, else real time.
    pub fn clock_mode(&self, scenario: Option<&Scenario>) -> ClockMode {
        self.clock
            .or(scenario.map(|s| s.clock))
            .unwrap_or(ClockMode::RealTime)
    }
}

/// A process's scenario before validation: read from `--scenario`, or made from its flags
/// without one, with its flags written into the fields they set. It remembers which flag set
/// which field, so that validation, which speaks for both, blames a refused value on its flag
/// (`--offset: d_x = 0: ...`) and any other on the file and the field.
#[derive(Debug, Clone)]
pub struct FlagScenario {
    scenario: Scenario,
    spec: Option<String>,
    /// (field prefix, flag), in the order the flags were applied.
    set_by: Vec<(String, String)>,
}

impl FlagScenario {
    /// The scenario of `--scenario` (a file or a built-in, parsed), else `make()`'s.
    pub fn new(
        swarm: &SwarmArgs,
        make: impl FnOnce() -> Result<Scenario, RunError>,
    ) -> Result<Self, RunError> {
        let scenario = match &swarm.scenario {
            Some(spec) => Scenario::read_or_builtin(spec)?,
            None => make()?,
        };
        Ok(Self {
            scenario,
            spec: swarm.scenario.clone(),
            set_by: Vec::new(),
        })
    }

    /// Whether it came from `--scenario` (else from flags alone).
    pub fn from_file(&self) -> bool {
        self.spec.is_some()
    }

    /// The scenario as it stands.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The index of vehicle `name`, or a usage error that lists the vehicles.
    pub fn vehicle_index(&self, name: &str) -> Result<usize, RunError> {
        scenario_vehicle(&self.scenario, name)?;
        self.scenario
            .vehicles
            .iter()
            .position(|v| v.name == name)
            .ok_or_else(|| RunError::Usage(format!("--vehicle {name:?}: no such vehicle")))
    }

    /// Applies `edit` for `flag`, which sets the fields under `fields` (TOML paths).
    pub fn set(&mut self, flag: &str, fields: &[String], edit: impl FnOnce(&mut Scenario)) {
        edit(&mut self.scenario);
        self.blame(flag, fields);
    }

    /// Blames errors under `fields` on `flag` (a flag, or a flag with what is missing).
    pub fn blame(&mut self, flag: &str, fields: &[String]) {
        self.set_by
            .extend(fields.iter().map(|f| (f.clone(), flag.to_string())));
    }

    /// Makes `name` known: a vehicle of the scenario, else an external one (a vehicle of the
    /// swarm this process knows by name only), added and blamed on `flag`.
    pub fn know(&mut self, name: &str, flag: &str) {
        if self.scenario.knows(name) {
            return;
        }
        self.scenario.external.push(ExternalVehicle {
            name: name.to_string(),
            successor: None,
            offset_m: None,
        });
        let i = self.scenario.external.len() - 1;
        self.blame(flag, &[format!("external[{i}].name")]);
    }

    /// The field of the `successor` of vehicle or external vehicle `name`, if it is known.
    pub fn successor_field(&self, name: &str) -> Option<String> {
        let s = &self.scenario;
        match s.vehicles.iter().position(|v| v.name == name) {
            Some(i) => Some(format!("vehicles[{i}].successor")),
            None => s
                .external
                .iter()
                .position(|v| v.name == name)
                .map(|i| format!("external[{i}].successor")),
        }
    }

    /// Validates (every check of [`Scenario::validate`]).
    pub fn validated(self) -> Result<ValidScenario, RunError> {
        let scenario = self.scenario.clone();
        scenario.validated().map_err(|e| self.explain(e))
    }

    /// Validates the swarm-wide fields, and the vehicles if any ([`Scenario::validated_swarm`]).
    pub fn validated_swarm(self) -> Result<ValidScenario, RunError> {
        let scenario = self.scenario.clone();
        scenario.validated_swarm().map_err(|e| self.explain(e))
    }

    /// The error, blamed on the flag that set its field (the most specific one), else on the file.
    fn explain(&self, e: ScenarioError) -> RunError {
        let flag = self
            .set_by
            .iter()
            .filter(|(field, _)| e.field_is_in(field))
            .max_by_key(|(field, _)| field.len())
            .map(|(_, flag)| flag.clone());
        RunError::Scenario(match (flag, &self.spec) {
            (Some(flag), _) => e.with_flag(flag),
            (None, Some(spec)) if e.file.is_none() => e.in_file(spec),
            (None, _) => e,
        })
    }
}

/// A vehicle named by `--vehicle`, with neither a path nor a leader yet: the one vehicle of the
/// scenario a process makes from its flags without `--scenario`.
pub fn flag_vehicle(name: &str) -> VehicleConfig {
    VehicleConfig::new(name, [0.0; 3])
}

/// The one-vehicle scenario of `vehicle` made from flags, blamed on `--vehicle` for its name.
pub fn one_vehicle(vehicle: VehicleConfig) -> Scenario {
    Scenario::with_vehicles(&vehicle.name.clone(), vec![vehicle])
}

/// Parses "real-time" / "lockstep".
pub fn parse_clock(s: &str) -> Result<ClockMode, String> {
    s.parse()
}

/// Parses "x,y,z" into three finite numbers.
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let v = parse_finite_list(s, 3..=3, "three comma-separated numbers x,y,z")?;
    Ok([v[0], v[1], v[2]])
}

/// Parses "dx,dy" or "dx,dy,dz" (finite numbers): `--handover-offset`.
pub fn parse_offset_2_or_3(s: &str) -> Result<[Option<f64>; 3], String> {
    let v = parse_finite_list(s, 2..=3, "dx,dy or dx,dy,dz")?;
    Ok([v.first().copied(), v.get(1).copied(), v.get(2).copied()])
}

/// Parses a comma-separated list of finite numbers whose length is in `lengths` (`expected`
/// says what was wanted, for the error); the errors name the component and its text.
pub fn parse_finite_list(
    s: &str,
    lengths: std::ops::RangeInclusive<usize>,
    expected: &str,
) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if !lengths.contains(&parts.len()) {
        return Err(format!("expected {expected}, got {s:?}"));
    }
    parts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let v: f64 = p
                .parse()
                .map_err(|_| format!("{p:?} (component {}) is not a number", i + 1))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!(
                    "component {} is {v}: numbers must be finite",
                    i + 1
                ))
            }
        })
        .collect()
}

/// Parses the measurement model named by `flag`: "pose" (Section 4) or "full-state"
/// (Section 3.3), each with its default noise.
pub fn parse_measurement_model(
    flag: &str,
    value: &str,
) -> Result<echelon_core::mocap::MeasurementModel, RunError> {
    use echelon_core::mocap::MeasurementModel;
    match value {
        "pose" => Ok(MeasurementModel::pose()),
        "full-state" | "full_state" => Ok(MeasurementModel::full_state()),
        other => Err(RunError::Usage(format!(
            "{flag} {other:?}: expected \"pose\" or \"full-state\""
        ))),
    }
}

/// A comma-separated list of vehicle names, as one argument.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NameList(pub Vec<String>);

/// Parses a comma-separated list of vehicle names.
pub fn parse_names(s: &str) -> Result<NameList, String> {
    let names: Vec<String> = s
        .split(',')
        .map(|x| x.trim().to_string())
        .filter(|x| !x.is_empty())
        .collect();
    for n in &names {
        validate_name(n).map_err(|e| e.to_string())?;
    }
    Ok(NameList(names))
}

/// A scenario's vehicle by name, or a usage error that lists the vehicles.
pub fn scenario_vehicle<'a>(
    scenario: &'a Scenario,
    name: &str,
) -> Result<&'a echelon_core::scenario::VehicleConfig, RunError> {
    scenario.vehicle(name).ok_or_else(|| {
        RunError::Usage(format!(
            "--vehicle {name:?} is not in scenario {:?} (vehicles: {})",
            scenario.name,
            scenario
                .vehicles
                .iter()
                .map(|v| v.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every binary's command line is well formed (clap's own consistency checks).
    #[test]
    fn command_lines_are_consistent() {
        crate::plant::PlantArgs::command().debug_assert();
        crate::mocap::MocapArgs::command().debug_assert();
        crate::brain::LeaderArgs::command().debug_assert();
        crate::brain::FollowerArgs::command().debug_assert();
        crate::launcher::EchelonArgs::command().debug_assert();
    }

    #[test]
    fn vectors_and_names_parse_with_clear_errors() {
        assert_eq!(super::parse_vec3("-1,0.48,0"), Ok([-1.0, 0.48, 0.0]));
        assert!(super::parse_vec3("1,2").unwrap_err().contains("three"));
        assert!(
            super::parse_vec3("1,x,2")
                .unwrap_err()
                .contains("component 2")
        );
        assert!(super::parse_vec3("1,inf,2").unwrap_err().contains("finite"));
        assert_eq!(super::parse_names("a, b").unwrap().0, vec!["a", "b"]);
        assert!(super::parse_names("a,b c").is_err());
    }
}
