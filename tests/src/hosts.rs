//! Several hosts on one machine, for the bridge's tests and benchmarks: each host is a Linux
//! network namespace of its own (made as root), joined to the first host by a veth pair with
//! test addresses, with its own iceoryx2 root folder and host name (`ECHELON_HOST`, and so its
//! own prefix in `/dev/shm`): nothing passes between two hosts but what goes over their link.
//! [`Net`] is the hosts alone (dropping it deletes the network namespaces, and with them the
//! veth pairs, and the root folders); [`Hosts`] is a [`Net`] with a test's [`Swarm`] on it:
//! dropping it stops every process it started, removes every host's iceoryx2 namespace, and
//! then drops the [`Net`], also when the test failed.

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

use crate::Swarm;

/// One host: a network namespace, an address, an iceoryx2 root folder and a host name.
#[derive(Debug, Clone)]
pub struct Host {
    /// Its host name in the swarm (`ECHELON_HOST`, a scenario's `host`).
    pub name: String,
    /// Its network namespace.
    pub netns: String,
    /// Its address on the link to the first host (for the first host: its address on the link
    /// to the second).
    pub address: String,
    /// The folder under which its swarm root folders are made (`ECHELON_IOX_ROOT`).
    pub root: PathBuf,
    /// Its end of its link to the first host (`None` for the first host).
    pub link: Option<String>,
}

/// Hosts joined in a star around the first one: host `i > 0` is `10.99.i.2`, and the first host
/// is `10.99.i.1` on the link to it. No processes: whoever starts processes on them stops those
/// before dropping this (which deletes the namespaces and the hosts' root folders).
pub struct Net {
    /// The hosts, the first one the hub.
    pub hosts: Vec<Host>,
    /// The network namespaces made so far (deleted when dropped).
    made: Vec<String>,
}

/// Hosts with a test's swarm on them (see the module's docs).
pub struct Hosts {
    /// The processes, all of the one swarm.
    pub swarm: Swarm,
    /// The hosts.
    pub net: Net,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Whether this process may make network namespaces (it is root).
pub fn can_make_hosts() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

impl Net {
    /// Makes hosts `names` (as root), or says what failed (what was made so far is removed).
    pub fn new(names: &[&str]) -> Result<Net, String> {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let mut me = Net {
            hosts: Vec::new(),
            made: Vec::new(),
        };
        for (i, name) in names.iter().enumerate() {
            let netns = format!("e{pid}x{n}{name}");
            ip(&["netns", "add", &netns])?;
            me.made.push(netns.clone());
            ip(&["-n", &netns, "link", "set", "lo", "up"])?;
            // Short: `<root>/<swarm>/` must fit iceoryx2's socket paths.
            let root = PathBuf::from(format!("/tmp/eh{pid}x{n}{name}"));
            std::fs::create_dir_all(&root)
                .map_err(|e| format!("host root folder {}: {e}", root.display()))?;
            me.hosts.push(Host {
                name: name.to_string(),
                netns,
                address: String::new(),
                root,
                link: None,
            });
            if i == 0 {
                continue;
            }
            let hub = me.hosts[0].netns.clone();
            let (hub_end, end) = (
                format!("v{}x{n}h{i}", pid % 100_000),
                format!("v{}x{n}e{i}", pid % 100_000),
            );
            let me_ns = me.hosts[i].netns.clone();
            ip(&[
                "link", "add", &hub_end, "netns", &hub, "type", "veth", "peer", "name", &end,
                "netns", &me_ns,
            ])?;
            let (hub_addr, addr) = (format!("10.99.{i}.1"), format!("10.99.{i}.2"));
            ip(&[
                "-n",
                &hub,
                "addr",
                "add",
                &format!("{hub_addr}/24"),
                "dev",
                &hub_end,
            ])?;
            ip(&["-n", &hub, "link", "set", &hub_end, "up"])?;
            ip(&[
                "-n",
                &me_ns,
                "addr",
                "add",
                &format!("{addr}/24"),
                "dev",
                &end,
            ])?;
            ip(&["-n", &me_ns, "link", "set", &end, "up"])?;
            if i == 1 {
                me.hosts[0].address = hub_addr;
            }
            me.hosts[i].address = addr;
            me.hosts[i].link = Some(end);
        }
        Ok(me)
    }

    /// The first host's address on the link to host `i`.
    pub fn hub_address_for(&self, i: usize) -> String {
        format!("10.99.{i}.1")
    }

    /// The command prefix and environment of a process on host `i`.
    pub fn on(&self, i: usize) -> (Vec<String>, Vec<(String, String)>) {
        let h = &self.hosts[i];
        (
            vec!["ip".into(), "netns".into(), "exec".into(), h.netns.clone()],
            vec![
                (
                    echelon_bus::ROOT_ENV.to_string(),
                    h.root.to_string_lossy().into_owned(),
                ),
                (echelon_bus::HOST_ENV.to_string(), h.name.clone()),
            ],
        )
    }

    /// Opens swarm `swarm`'s bus on host `i` as node `node` (the calling process is not in the
    /// host's network namespace, which shared memory does not need).
    pub fn bus(
        &self,
        i: usize,
        swarm: &str,
        node: &str,
    ) -> Result<echelon_bus::Bus, echelon_bus::BusOpenError> {
        let h = &self.hosts[i];
        echelon_bus::Bus::open_on(&h.root, Some(&h.name), swarm, node)
    }

    /// Sets host `i`'s link to the first host down (`false`) or up.
    pub fn set_link(&self, i: usize, up: bool) -> Result<(), String> {
        let h = &self.hosts[i];
        let link = h
            .link
            .as_deref()
            .ok_or("the first host has no link of its own")?;
        ip(&[
            "-n",
            &h.netns,
            "link",
            "set",
            link,
            if up { "up" } else { "down" },
        ])
    }

    /// Removes swarm `swarm`'s iceoryx2 namespace on every host (after its processes are
    /// gone); says what could not be removed.
    pub fn remove_swarm(&self, swarm: &str) {
        for h in &self.hosts {
            if let Err(e) = echelon_bus::remove_namespace_on(&h.root, Some(&h.name), swarm) {
                eprintln!("host {}: cannot remove the swarm's namespace: {e}", h.name);
            }
        }
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for h in &self.hosts {
            let _ = std::fs::remove_dir(&h.root);
        }
        for ns in &self.made {
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("{e}");
            }
        }
    }
}

impl Hosts {
    /// Makes hosts `names` for test `tag`, or `None` (after the notice of
    /// [`crate::skip_outside_ci`], which fails under CI) when not root.
    pub fn new(tag: &str, names: &[&str]) -> Option<Hosts> {
        if !can_make_hosts() {
            crate::skip_outside_ci(
                tag,
                "making network namespaces needs root",
                "CI runs as root",
            );
            return None;
        }
        let net = Net::new(names).unwrap_or_else(|e| panic!("making the hosts: {e}"));
        Some(Hosts {
            swarm: Swarm::new(tag),
            net,
        })
    }

    /// The hosts, the first one the hub.
    pub fn hosts(&self) -> &[Host] {
        &self.net.hosts
    }

    /// The swarm's name.
    pub fn name(&self) -> String {
        self.swarm.name.clone()
    }

    /// The first host's address on the link to host `i`.
    pub fn hub_address_for(&self, i: usize) -> String {
        self.net.hub_address_for(i)
    }

    /// The command prefix and environment of a process on host `i`.
    pub fn on(&self, i: usize) -> (Vec<String>, Vec<(String, String)>) {
        self.net.on(i)
    }

    /// Starts `bin` with `args` (and `--swarm`) on host `i`; its index in [`Hosts::swarm`].
    pub fn start(&mut self, i: usize, label: &str, bin: &str, args: &[&str]) -> usize {
        let (wrapper, env) = self.on(i);
        self.swarm.start_wrapped(label, &wrapper, &env, bin, args)
    }

    /// Starts `bin` with exactly `args` on host `i` (for `echelon run ... --swarm NAME`, whose
    /// subcommand comes first); its index in [`Hosts::swarm`].
    pub fn start_exactly(&mut self, i: usize, label: &str, bin: &str, args: &[&str]) -> usize {
        let (wrapper, env) = self.on(i);
        self.swarm
            .start_wrapped_exactly(label, &wrapper, &env, bin, args)
    }

    /// Opens the swarm's bus on host `i` as node `node` (this test process is not in the
    /// host's network namespace, which shared memory does not need).
    pub fn bus(&self, i: usize, node: &str) -> echelon_bus::Bus {
        self.net
            .bus(i, &self.swarm.name, node)
            .expect("opening a host's bus")
    }

    /// Sets host `i`'s link to the first host down (`false`) or up.
    pub fn set_link(&self, i: usize, up: bool) {
        self.net.set_link(i, up).expect("setting a link");
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        self.swarm.stop_all();
        self.net.remove_swarm(&self.swarm.name);
        // then the fields: the swarm (nothing left to stop), the net (namespaces deleted)
    }
}
