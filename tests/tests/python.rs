//! The Python package's tests (`python/tests/`, pytest), one `#[test]` per pytest file, so
//! `cargo test --workspace` runs them against the binaries it built: each runs
//! `python3 -m pytest -q python/tests/<file>` with `ECHELON_BIN_DIR` naming the harness's
//! [`bin_dir`], a fresh `ECHELON_IOX_ROOT`, and `PYTHONPATH` holding the checkout's `python/`
//! (so the package tested is this tree's, installed or not).
//!
//! Without a Python that imports `echelon`, `iceoryx2`, `pytest` and `numpy`, a test prints
//! `SKIPPED <test>: <why>` and passes; under CI (env `CI` set, where `.ci/run` installs them) it
//! fails. To add a pytest file: one more `#[test]` calling [`pytest`] with its name.

use echelon_tests::{TempDir, bin_dir};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The repository's root (the tests crate is `<root>/tests`).
fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the repository root")
        .to_path_buf()
}

/// A `python3` with this tree's package on its path and `iox_root` as `ECHELON_IOX_ROOT`.
fn python3(iox_root: &Path) -> Command {
    let mut cmd = Command::new("python3");
    cmd.current_dir(repo())
        .env("PYTHONPATH", repo().join("python"))
        .env("ECHELON_IOX_ROOT", iox_root)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null());
    cmd
}

/// Why Python cannot run the tests (`None`: it can).
fn missing_python(iox_root: &Path) -> Option<String> {
    match python3(iox_root)
        .args(["-c", "import echelon, iceoryx2, pytest, numpy"])
        .output()
    {
        Err(e) => Some(format!("cannot run python3: {e}")),
        Ok(o) if !o.status.success() => Some(format!(
            "python3 cannot import echelon, iceoryx2, pytest and numpy: {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )),
        Ok(_) => None,
    }
}

/// Runs `python3 -m pytest -q python/tests/<file>`; panics with its output when a test fails.
fn pytest(test: &str, file: &str) {
    // Short (iceoryx2's socket paths), under /tmp, removed afterwards (conftest's `iox_root`
    // gives each pytest test its own folder under it).
    let iox = TempDir::new("py");
    if let Some(why) = missing_python(iox.path()) {
        echelon_tests::skip_outside_ci(test, &why, ".ci/run installs the package and pytest");
        return;
    }
    let out = python3(iox.path())
        .env("ECHELON_BIN_DIR", bin_dir())
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(Path::new("python/tests").join(file))
        .output()
        .unwrap_or_else(|e| panic!("python3 -m pytest {file}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "python3 -m pytest -q python/tests/{file}: {}\n{stdout}\n{stderr}",
        out.status
    );
    // pytest's summary line ("12 passed in 3.1s"): tests ran, and none was skipped (a skipped
    // test checks nothing; pytest exits 5 when it collected none).
    let summary = stdout.lines().last().unwrap_or("");
    assert!(
        summary.contains(" passed") && !summary.contains("skipped"),
        "python/tests/{file}: {summary}\n{stdout}"
    );
    eprintln!("{test}: {summary}");
}

/// The ctypes classes and numpy dtypes against `shared/messages/layout.json`.
#[test]
fn python_layout() {
    pytest("python_layout", "test_layout.py");
}

/// The namespace, topics, receive checks, owners, claims and layout refusals, with Rust
/// processes on the other side where it matters.
#[test]
fn python_swarm() {
    pytest("python_swarm", "test_swarm.py");
}

/// The live tap on a hand-started lockstep swarm, in-process and as its command line.
#[test]
fn python_tap() {
    pytest("python_tap", "test_tap.py");
}

/// The Python vehicle: `examples/python_follower.py` by hand and in a cascade by `echelon run`
/// (a scenario `brain_command`), and Python's NaN and stale frames refused by Rust receivers.
#[test]
fn python_vehicle() {
    pytest("python_vehicle", "test_vehicle.py");
}

/// `echelon.load`: two lockstep flights' recordings (one of them a killed recorder's) against
/// `echelon export`, the MCAP statistics and `echelon report`; cut, stopped and bad files.
#[test]
fn python_recording() {
    pytest("python_recording", "test_recording.py");
}
