//! External brains: a vehicle whose scenario entry names a `brain_command`
//! ([`echelon_core::scenario::VehicleConfig::brain_command`]) is flown by `echelon run` with that
//! command as its brain, in place of `leader-proc` or `follower-proc`, e.g. the Python follower
//! `examples/python_follower.py`. It gets the arguments a Rust brain gets after its own, and the
//! launcher's messages, its fault targets and its log name it `<program>:<vehicle>` (the
//! program's file name: `python3:p1`, log `python3-p1.log`).

use std::path::{Path, PathBuf};

/// An external brain's command line, its paths resolved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExternalBrain {
    /// The program: a path, or a bare name that is looked up on `PATH`.
    pub program: PathBuf,
    /// Its own arguments (the launcher appends a brain's arguments after them).
    pub args: Vec<String>,
    /// `<program's file name>:<vehicle>`, its name in the launcher's messages.
    pub name: String,
    /// `<program's file name>-<vehicle>.log`.
    pub log: String,
}

/// Resolves one element of a brain command: one with a `/` that is not absolute is a path,
/// taken in `scenario_dir` when it names something there, else in `cwd`; one without a `/` is
/// kept as it is.
fn resolve(element: &str, scenario_dir: Option<&Path>, cwd: &Path) -> String {
    let p = Path::new(element);
    if !element.contains('/') || p.is_absolute() {
        return element.to_string();
    }
    let base = match scenario_dir {
        Some(d) if d.join(p).exists() => d.to_path_buf(),
        _ => cwd.to_path_buf(),
    };
    let base = if base.is_absolute() {
        base
    } else {
        cwd.join(base)
    };
    base.join(p).display().to_string()
}

impl ExternalBrain {
    /// The brain of `vehicle` for a validated, non-empty `command` of the scenario file
    /// `scenario_file` (`None` for a built-in scenario), relative paths resolved against the
    /// scenario's folder, then `cwd` (module doc). `None` for an empty command (validation
    /// refuses it).
    pub fn new(
        vehicle: &str,
        command: &[String],
        scenario_file: Option<&Path>,
        cwd: &Path,
    ) -> Option<Self> {
        let (program, rest) = command.split_first()?;
        let dir = scenario_file.map(|f| match f.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        });
        let program = resolve(program, dir.as_deref(), cwd);
        let short = Path::new(&program)
            .file_name()
            .map_or_else(|| program.clone(), |n| n.to_string_lossy().into_owned());
        Some(Self {
            args: rest
                .iter()
                .map(|a| resolve(a, dir.as_deref(), cwd))
                .collect(),
            name: format!("{short}:{vehicle}"),
            log: format!("{short}-{vehicle}.log"),
            program: PathBuf::from(program),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::ExternalBrain;
    use std::path::Path;

    #[test]
    fn paths_resolve_against_the_scenario_folder_then_the_current_one() {
        let dir = std::env::temp_dir().join(format!("echelon-extbrain-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).expect("temp dir");
        std::fs::write(dir.join("sub/brain.py"), "").expect("write");
        let scenario = dir.join("s.toml");
        let cwd = Path::new("/work/here");
        let cmd: Vec<String> = [
            "python3",
            "sub/brain.py",
            "examples/x.py",
            "-v",
            "/abs/y.py",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let b = ExternalBrain::new("p1", &cmd, Some(&scenario), cwd).expect("a command");
        assert_eq!(b.program, Path::new("python3"));
        assert_eq!(
            b.args,
            vec![
                dir.join("sub/brain.py").display().to_string(),
                "/work/here/examples/x.py".to_string(),
                "-v".to_string(),
                "/abs/y.py".to_string(),
            ]
        );
        assert_eq!(b.name, "python3:p1");
        assert_eq!(b.log, "python3-p1.log");
        // A relative scenario path and a program with a folder: made absolute, named by its file.
        let own: Vec<String> = vec!["./bin/my-brain".into()];
        let b = ExternalBrain::new("f2", &own, Some(Path::new("s.toml")), cwd).expect("a command");
        assert_eq!(b.program, Path::new("/work/here/./bin/my-brain"));
        assert_eq!(b.name, "my-brain:f2");
        // A built-in scenario has no folder: the current one.
        let b = ExternalBrain::new("f2", &cmd, None, cwd).expect("a command");
        assert_eq!(b.args[0], "/work/here/sub/brain.py");
        assert!(ExternalBrain::new("f2", &[], None, cwd).is_none());
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
