//! `echelon-bridge`'s command line and the Zenoh configuration it makes from it.

use echelon_bus::{TopicKind, validate_name};
use zenoh::config::{Config, EndPoint};

/// `echelon-bridge`: one swarm's topics between this host and others, over Zenoh.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "echelon-bridge",
    version,
    about = "Carries an Echelon swarm's topics between hosts over Zenoh: local topics out, the \
             other hosts' topics in, for processes that do not know the difference"
)]
pub struct BridgeArgs {
    /// The swarm (its iceoryx2 namespace on this host, and its Zenoh keys echelon/<swarm>/...).
    #[arg(long)]
    pub swarm: String,
    /// This host's name in the swarm (a scenario's `host = "..."`). Default: $ECHELON_HOST, else
    /// the machine's host name.
    #[arg(long)]
    pub host: Option<String>,
    /// Zenoh endpoint to listen on, e.g. tcp/10.0.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to: another host's bridge, or a Zenoh router (repeatable; in
    /// peer mode retried until it answers, in client mode the bridge stops if none answers).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh mode: "peer" (bridges talk to each other, or through a router) or "client" (only
    /// through the router of --connect).
    #[arg(long, default_value = "peer")]
    pub mode: String,
    /// Find other bridges by UDP multicast scouting (off unless asked: it reaches every
    /// machine of the network).
    #[arg(long)]
    pub scout: bool,
    /// Bring out only these topics, comma-separated `vehicle/kind` (`f1/pose,mocap/frame`; `*`
    /// for any vehicle or kind: `*/status`). Default: every topic that has a publisher here.
    #[arg(long, value_name = "LIST")]
    pub topics: Option<String>,
}

/// One `vehicle/kind` pattern of `--topics`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicPattern {
    /// The vehicle, `None` for any.
    pub vehicle: Option<String>,
    /// The kind, `None` for any.
    pub kind: Option<TopicKind>,
}

impl TopicPattern {
    /// Whether the topic matches.
    pub fn matches(&self, vehicle: &str, kind: TopicKind) -> bool {
        self.vehicle.as_deref().is_none_or(|v| v == vehicle) && self.kind.is_none_or(|k| k == kind)
    }
}

/// The checked options.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// The swarm.
    pub swarm: String,
    /// This host's name.
    pub host: String,
    /// `--topics`, if given.
    pub topics: Option<Vec<TopicPattern>>,
    /// The Zenoh session's configuration.
    pub zenoh: Config,
    /// The endpoints, for the log.
    pub listen: Vec<String>,
    /// The endpoints, for the log.
    pub connect: Vec<String>,
}

/// Parses `--topics`: `vehicle/kind` items, comma-separated, `*` for any.
pub fn parse_topics(list: &str) -> Result<Vec<TopicPattern>, String> {
    list.split(',')
        .map(|item| {
            let item = item.trim();
            let (vehicle, kind) = item.split_once('/').ok_or_else(|| {
                format!("--topics: {item:?} is not vehicle/kind (e.g. f1/pose, */status)")
            })?;
            let vehicle = match vehicle {
                "*" => None,
                v => {
                    validate_name(v).map_err(|e| format!("--topics: {item:?}: {e}"))?;
                    Some(v.to_string())
                }
            };
            let kind = match kind {
                "*" => None,
                k => Some(
                    k.parse::<TopicKind>()
                        .map_err(|e| format!("--topics: {item:?}: {e}"))?,
                ),
            };
            Ok(TopicPattern { vehicle, kind })
        })
        .collect()
}

/// This machine's host name as a swarm name: letters, digits, '-' and '_' kept, anything else
/// (a domain's dots) ends it; `None` if nothing is left.
fn machine_host_name() -> Option<String> {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname").ok()?;
    let name: String = name
        .trim()
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
        .take(echelon_bus::MAX_NAME_LEN)
        .collect();
    (!name.is_empty()).then_some(name)
}

fn endpoints(flag: &str, list: &[String]) -> Result<String, String> {
    for e in list {
        e.parse::<EndPoint>().map_err(|why| {
            format!("{flag} {e:?}: not a Zenoh endpoint (expected e.g. tcp/10.0.0.1:7447): {why}")
        })?;
    }
    serde_json::to_string(list).map_err(|e| format!("{flag}: {e}"))
}

impl BridgeArgs {
    /// Checks the arguments and makes the Zenoh configuration.
    pub fn config(&self) -> Result<BridgeConfig, String> {
        validate_name(&self.swarm).map_err(|e| format!("--swarm {:?}: {e}", self.swarm))?;
        let host = match &self.host {
            Some(h) => h.clone(),
            None => echelon_bus::host_from_env()
                .or_else(machine_host_name)
                .ok_or("--host: no host name given, none in $ECHELON_HOST, and none readable")?,
        };
        validate_name(&host).map_err(|e| format!("--host {host:?}: {e}"))?;
        if self.mode != "peer" && self.mode != "client" {
            return Err(format!(
                "--mode {:?}: expected \"peer\" or \"client\"",
                self.mode
            ));
        }
        if self.mode == "client" && self.connect.is_empty() {
            return Err("--mode client: give the router's endpoint with --connect".into());
        }
        let topics = self.topics.as_deref().map(parse_topics).transpose()?;
        let mut zenoh = Config::default();
        let set = |z: &mut Config, key: &str, value: &str| {
            z.insert_json5(key, value)
                .map_err(|e| format!("Zenoh configuration {key} = {value}: {e}"))
        };
        set(&mut zenoh, "mode", &format!("{:?}", self.mode))?;
        set(
            &mut zenoh,
            "listen/endpoints",
            &endpoints("--listen", &self.listen)?,
        )?;
        set(
            &mut zenoh,
            "connect/endpoints",
            &endpoints("--connect", &self.connect)?,
        )?;
        set(
            &mut zenoh,
            "scouting/multicast/enabled",
            if self.scout { "true" } else { "false" },
        )?;
        Ok(BridgeConfig {
            swarm: self.swarm.clone(),
            host,
            topics,
            zenoh,
            listen: self.listen.clone(),
            connect: self.connect.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn args(extra: &[&str]) -> BridgeArgs {
        let mut all = vec!["echelon-bridge", "--swarm", "lab", "--host", "a"];
        all.extend_from_slice(extra);
        BridgeArgs::try_parse_from(all).unwrap()
    }

    #[test]
    fn a_bad_endpoint_is_named_with_its_flag() {
        let e = args(&["--connect", "10.0.0.1:7447"]).config().unwrap_err();
        assert!(
            e.starts_with("--connect \"10.0.0.1:7447\": not a Zenoh endpoint"),
            "{e}"
        );
        assert!(args(&["--listen", "tcp/10.0.0.1:7447"]).config().is_ok());
    }

    #[test]
    fn topic_patterns_name_what_is_wrong() {
        let p = parse_topics("f1/pose,*/status,mocap/*").unwrap();
        assert!(p[0].matches("f1", TopicKind::Pose) && !p[0].matches("f2", TopicKind::Pose));
        assert!(p[1].matches("f9", TopicKind::Status));
        assert!(p[2].matches("mocap", TopicKind::Frame));
        assert_eq!(
            parse_topics("f1").unwrap_err(),
            "--topics: \"f1\" is not vehicle/kind (e.g. f1/pose, */status)"
        );
        assert!(
            parse_topics("f1/speed")
                .unwrap_err()
                .contains("unknown topic kind")
        );
    }

    #[test]
    fn bad_names_and_modes_are_refused() {
        assert!(
            args(&["--mode", "router"])
                .config()
                .unwrap_err()
                .contains("--mode")
        );
        assert!(
            args(&["--mode", "client"])
                .config()
                .unwrap_err()
                .contains("--connect")
        );
        let e = BridgeArgs::try_parse_from(["b", "--swarm", "lab", "--host", "a.b"])
            .unwrap()
            .config()
            .unwrap_err();
        assert!(e.starts_with("--host \"a.b\""), "{e}");
    }
}
