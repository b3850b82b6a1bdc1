//! Reading scenarios: TOML text, files and the built-ins, parsed (and, for `load*` and
//! [`Scenario::builtin`], validated).

use super::error::err;
use super::*;
use ScenarioErrorKind as K;

impl Scenario {
    /// Parses TOML text; `file` is only used in error messages. Does not validate.
    pub fn parse(text: &str, file: Option<&Path>) -> Result<Self, ScenarioError> {
        toml::from_str::<Scenario>(text).map_err(|e| {
            let mut message = e.message().to_string();
            let kind = if message.starts_with("unknown field") {
                K::UnknownField
            } else if message.starts_with("missing field") {
                K::MissingField
            } else {
                K::Parse
            };
            if let Some(span) = e.span() {
                // Lines before the error's start, plus its own.
                let line = text.as_bytes()[..span.start.min(text.len())]
                    .iter()
                    .filter(|b| **b == b'\n')
                    .count()
                    + 1;
                message = format!("line {line}: {message}");
            }
            ScenarioError {
                file: file.map(Path::to_path_buf),
                cause: Some(Arc::new(e)),
                ..err(kind, "", message)
            }
        })
    }

    /// Reads and parses a scenario file. Does not validate.
    pub fn read(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            ScenarioError {
                message: format!("cannot read: {e}"),
                ..ScenarioError::caused_by(K::Read, "", e)
            }
            .in_file(path)
        })?;
        Self::parse(&text, Some(path))
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<ValidScenario, ScenarioError> {
        Self::read(path)?.validated().map_err(|e| e.in_file(path))
    }

    /// A built-in scenario by name, parsed but not validated (to edit it, then validate).
    pub fn parse_builtin(name: &str) -> Result<Self, ScenarioError> {
        let (_, text) = BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| no_such_scenario(name))?;
        Self::parse(text, Some(Path::new(name)))
    }

    /// A built-in scenario by name, validated.
    pub fn builtin(name: &str) -> Result<ValidScenario, ScenarioError> {
        Self::parse_builtin(name)?
            .validated()
            .map_err(|e| e.in_file(name))
    }

    /// A scenario from a file path, or a built-in one by name if no such file exists; parsed,
    /// not validated (a process applies its flags first).
    pub fn read_or_builtin(spec: &str) -> Result<Self, ScenarioError> {
        let path = Path::new(spec);
        if path.exists() {
            Self::read(path)
        } else {
            Self::parse_builtin(spec)
        }
    }

    /// A scenario from a file path, or a built-in one by name if no such file exists, validated.
    pub fn load_or_builtin(spec: &str) -> Result<ValidScenario, ScenarioError> {
        Self::read_or_builtin(spec)?
            .validated()
            .map_err(|e| e.in_file(spec))
    }
}

fn no_such_scenario(spec: &str) -> ScenarioError {
    err(
        K::NoSuchScenario,
        "",
        format!(
            "no such file, and no built-in scenario of that name (built-in: {})",
            BUILTIN
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    )
    .in_file(spec)
}
