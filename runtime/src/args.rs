//! Command-line pieces shared by the binaries.

use crate::exit::RunError;
use echelon_core::scenario::{ClockMode, Scenario, check_name};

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
        check_name(&self.swarm).map_err(|m| RunError::Usage(format!("--swarm: {m}")))
    }

    /// The scenario, if one was given, validated.
    pub fn load_scenario(&self) -> Result<Option<Scenario>, RunError> {
        self.scenario
            .as_deref()
            .map(|s| {
                let sc =
                    Scenario::load_or_builtin(s).map_err(|e| RunError::Usage(e.to_string()))?;
                sc.validate().map_err(|e| RunError::Usage(e.to_string()))?;
                Ok(sc)
            })
            .transpose()
    }

    /// The clock mode: the flag, else the scenario's, else real time.
    pub fn clock_mode(&self, scenario: Option<&Scenario>) -> ClockMode {
        self.clock
            .or(scenario.map(|s| s.clock))
            .unwrap_or(ClockMode::RealTime)
    }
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
        check_name(n)?;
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
