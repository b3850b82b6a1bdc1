//! Which part of a scenario `echelon run` flies here, in a scenario that spans hosts
//! ([`Scenario::hosts`]): `echelon run --host NAME` on each host starts the brains and plants of
//! the vehicles of NAME and NAME's bridge (`echelon-bridge`); the first host also runs the
//! motion-capture emulator and the recorder, and gathers the summary.
//!
//! The bridge of each host listens on its `listen` (else its `endpoint`) and connects to the
//! `endpoint` of every host listed before it, so each pair of hosts is joined once, whichever
//! starts first (a peer retries its connections until they answer). The first host brings out every topic of its swarm (the mocap
//! publishes every vehicle's poses there); every other host brings out only its own vehicles'
//! topics (`--topics v/*`), so nothing of its launcher crosses.

use echelon_core::scenario::Scenario;

/// This host's share of a scenario that spans hosts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostShare {
    /// This host's name.
    pub host: String,
    /// The first host: the mocap emulator, the recorder and the summary are here.
    pub runs_mocap: bool,
    /// The first host's name.
    pub mocap_host: String,
    /// The vehicles that fly here, in the scenario's order.
    pub vehicles: Vec<String>,
    /// The bridge's arguments after `--swarm S` (`--host`, `--listen`, `--connect`, and
    /// `--topics` on every host but the first).
    pub bridge_args: Vec<String>,
}

impl HostShare {
    /// Whether vehicle `name` flies here.
    pub fn flies(&self, name: &str) -> bool {
        self.vehicles.iter().any(|v| v == name)
    }
}

/// Where `--host`'s value came from: the flag, or `$ECHELON_HOST`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostFrom {
    /// `--host NAME`.
    Flag,
    /// `$ECHELON_HOST` (which also names the host's iceoryx2 namespace, and may be set for a
    /// scenario that names no hosts).
    Env,
}

/// This host's share of `scenario`: `None` for a scenario without `[[hosts]]` (everything flies
/// here). Errors (for `--host`, or the scenario) say what is wrong and what to give.
pub fn share_of(
    scenario: &Scenario,
    host: Option<(&str, HostFrom)>,
) -> Result<Option<HostShare>, String> {
    let names: Vec<&str> = scenario.hosts.iter().map(|h| h.name.as_str()).collect();
    let (host, from) = match (host, names.is_empty()) {
        (None, true) | (Some((_, HostFrom::Env)), true) => return Ok(None),
        (Some((h, HostFrom::Flag)), true) => {
            return Err(format!(
                "--host {h:?}: the scenario names no hosts (add [[hosts]] entries, or fly it without --host)"
            ));
        }
        (None, false) => {
            return Err(format!(
                "the scenario spans hosts ({}): give the host this is, --host NAME (or set ECHELON_HOST)",
                names.join(", ")
            ));
        }
        (Some(h), false) => h,
    };
    let Some(here) = scenario.host(host) else {
        let given = match from {
            HostFrom::Flag => format!("--host {host:?}"),
            HostFrom::Env => format!("ECHELON_HOST={host:?}"),
        };
        return Err(format!(
            "{given}: not a host of the scenario ({}); give one of them with --host",
            names.join(", ")
        ));
    };
    let mocap_host = names[0].to_string();
    let runs_mocap = here.name == mocap_host;
    let vehicles: Vec<String> = scenario
        .vehicles
        .iter()
        .filter(|v| scenario.host_of(v) == Some(host))
        .map(|v| v.name.clone())
        .collect();
    let mut bridge_args = vec![
        "--host".to_string(),
        here.name.clone(),
        "--listen".into(),
        here.listen_endpoint().to_string(),
    ];
    for other in scenario.hosts.iter().take_while(|h| h.name != here.name) {
        bridge_args.extend(["--connect".to_string(), other.endpoint.clone()]);
    }
    if !runs_mocap {
        if vehicles.is_empty() {
            return Err(format!(
                "host {host:?} flies no vehicle of the scenario and the mocap flies on {mocap_host:?}: nothing to start here"
            ));
        }
        // Nothing but its vehicles' own topics leaves a host without the mocap.
        let topics: Vec<String> = vehicles.iter().map(|v| format!("{v}/*")).collect();
        bridge_args.extend(["--topics".to_string(), topics.join(",")]);
    }
    Ok(Some(HostShare {
        host: here.name.clone(),
        runs_mocap,
        mocap_host,
        vehicles,
        bridge_args,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use echelon_core::scenario::HostConfig;

    fn two_hosts() -> Scenario {
        let mut s = Scenario::parse_builtin("section-4").expect("built-in");
        s.hosts = vec![
            HostConfig {
                name: "a".into(),
                endpoint: "tcp/10.0.0.1:7447".into(),
                listen: None,
            },
            HostConfig {
                name: "b".into(),
                endpoint: "tcp/10.0.0.2:7447".into(),
                listen: Some("tcp/0.0.0.0:7447".into()),
            },
        ];
        s.vehicles[1].host = Some("b".into());
        s.vehicles[2].host = Some("b".into());
        s
    }

    #[test]
    fn each_host_gets_its_vehicles_and_a_bridge_to_the_others() {
        let s = two_hosts();
        let a = share_of(&s, Some(("a", HostFrom::Flag)))
            .expect("a")
            .expect("share");
        assert!(a.runs_mocap && a.flies("leader") && !a.flies("f1"));
        assert_eq!(a.vehicles, ["leader"]);
        assert_eq!(
            a.bridge_args,
            ["--host", "a", "--listen", "tcp/10.0.0.1:7447"]
        );
        let b = share_of(&s, Some(("b", HostFrom::Env)))
            .expect("b")
            .expect("share");
        assert!(!b.runs_mocap);
        assert_eq!(b.mocap_host, "a");
        assert_eq!(b.vehicles, ["f1", "f2"]);
        assert_eq!(
            b.bridge_args,
            [
                "--host",
                "b",
                "--listen",
                "tcp/0.0.0.0:7447",
                "--connect",
                "tcp/10.0.0.1:7447",
                "--topics",
                "f1/*,f2/*"
            ]
        );
    }

    #[test]
    fn a_wrong_or_missing_host_is_said() {
        let s = two_hosts();
        let e = share_of(&s, None).expect_err("no host");
        assert!(
            e.contains("spans hosts (a, b)") && e.contains("--host"),
            "{e}"
        );
        let e = share_of(&s, Some(("c", HostFrom::Flag))).expect_err("c");
        assert!(
            e.starts_with("--host \"c\": not a host of the scenario (a, b)"),
            "{e}"
        );
        let e = share_of(&s, Some(("c", HostFrom::Env))).expect_err("c");
        assert!(e.starts_with("ECHELON_HOST=\"c\""), "{e}");
        let mut idle = s.clone();
        idle.vehicles[1].host = None;
        idle.vehicles[2].host = None;
        let e = share_of(&idle, Some(("b", HostFrom::Flag))).expect_err("idle");
        assert!(e.contains("nothing to start here"), "{e}");
        let one = Scenario::parse_builtin("section-4").expect("built-in");
        let e = share_of(&one, Some(("a", HostFrom::Flag))).expect_err("no hosts");
        assert!(e.contains("names no hosts"), "{e}");
        // $ECHELON_HOST names the namespace of a one-host swarm too: not an error.
        assert_eq!(share_of(&one, Some(("a", HostFrom::Env))), Ok(None));
        assert_eq!(share_of(&one, None), Ok(None));
    }
}
