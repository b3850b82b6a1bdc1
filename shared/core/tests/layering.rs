//! The layering the README's workspace table states, checked on the resolved dependency graph
//! (`cargo tree`, offline, from the committed Cargo.lock): the core has no transport in it, and
//! the messages crate has only iceoryx2's `ZeroCopySend` trait crates, not its runtime.

use std::process::Command;

/// The names of the normal (not dev, not build) dependencies of `package`, transitively.
fn dependencies_of(package: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-p",
            package,
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("running cargo tree");
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let deps: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect();
    assert!(
        deps.len() > 5,
        "{package}: suspiciously few dependencies: {deps:?}"
    );
    deps
}

#[test]
fn the_core_depends_on_neither_iceoryx2_nor_libc() {
    let deps = dependencies_of("echelon-core");
    assert!(deps.iter().any(|d| d == "nalgebra"), "{deps:?}");
    let transport: Vec<&String> = deps
        .iter()
        .filter(|d| d.starts_with("iceoryx2") || *d == "libc")
        .collect();
    assert!(transport.is_empty(), "the core pulls in {transport:?}");
}

#[test]
fn the_messages_need_only_the_zero_copy_trait_of_iceoryx2() {
    let deps = dependencies_of("echelon-messages");
    assert!(deps.iter().any(|d| d == "echelon-core"), "{deps:?}");
    assert!(
        deps.iter().any(|d| d == "iceoryx2-bb-elementary-traits"),
        "{deps:?}"
    );
    for runtime in ["iceoryx2", "iceoryx2-cal", "iceoryx2-bb-posix"] {
        assert!(
            !deps.iter().any(|d| d == runtime),
            "echelon-messages pulls in {runtime}"
        );
    }
}
