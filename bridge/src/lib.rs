//! `echelon-bridge`: one swarm across hosts. On each host a bridge brings the swarm's local
//! topics out onto Zenoh and the other hosts' topics in, into the host's own iceoryx2
//! namespace, so brains, plants, the mocap emulator and the recorder work across hosts with
//! no change: a plant on host b is discovered by the mocap on host a by its truth topic, a
//! follower on b reads its leader's poses and status as it does on one host, and in lockstep
//! the barrier waits for b's plants through the bridges.
//!
//! - Keys ([`keys`]): `echelon/<swarm>/<vehicle>/<kind>` for data (any Zenoh program can read
//!   a swarm there, e.g. `echelon/<swarm>/*/pose`), and a liveliness token
//!   `echelon/<swarm>/<vehicle>/<kind>/<host>` per topic a host brings out.
//! - Payloads ([`wire`]) cross as their fixed-size bytes, with the type name and the layout's
//!   fingerprint checked on arrival: a mismatch is refused, counted and said, never
//!   reinterpreted.
//! - No loops: a bridge brings out only what a publisher of another node than its own import
//!   published here, and its export port passes over its import's samples
//!   ([`echelon_bus::Subscriber::excluding_node`]).
//! - What crosses follows what the other side reads: a bridge subscribes on Zenoh only to the
//!   keys of topics that something on its host reads, and Zenoh sends a sample only to hosts
//!   that subscribe to its key. `--topics` narrows what a host brings out.
//! - Names: one bridge per swarm and host ([`echelon_bus::Role::Bridge`]); for the processes
//!   of other hosts it holds their names here (see [`import`](crate#names)), so a duplicate of
//!   another host's vehicle started here is refused.
//!
//! Two threads, each with its own bus node (iceoryx2 ports stay on the thread that made them):
//! the export waits on the local topics and puts on Zenoh; the import takes what Zenoh's
//! callbacks queue (in arrival order, one queue) and publishes it here.

pub mod keys;
pub mod options;
pub mod wire;

mod export;
mod import;
mod ports;

use std::collections::BTreeSet;
use std::sync::mpsc::{channel, sync_channel};
use std::sync::{Arc, Mutex};

use echelon_bus::{Bus, Role, say};
use echelon_runtime::exit::RunError;
use echelon_runtime::signals::StopFlag;
use zenoh::Wait as _;

pub use options::{BridgeArgs, BridgeConfig};

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(args: BridgeArgs) -> Result<(), RunError> {
    let config = args.config().map_err(RunError::Usage)?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    run_with(&config, &stop)
}

/// Runs the bridge with a checked configuration until `stop` is set. Refused (exit 3) while
/// another bridge of the swarm runs on this host.
pub fn run_with(config: &BridgeConfig, stop: &StopFlag) -> Result<(), RunError> {
    let _claim = echelon_runtime::owners::claim(&config.swarm, Role::Bridge)?;
    let session = zenoh::open(config.zenoh.clone())
        .wait()
        .map_err(|e| RunError::Failed(format!("opening the Zenoh session: {e}")))?;
    say!(
        "echelon-bridge: swarm {} on host {}, Zenoh id {}, listening on [{}], connecting to [{}]",
        config.swarm,
        config.host,
        session.zid(),
        config.listen.join(", "),
        config.connect.join(", ")
    );
    let published_here: export::PublishedHere = Arc::new(Mutex::new(BTreeSet::new()));
    let (tx, rx) = sync_channel(import::QUEUE);
    let to_import = tx.clone();
    let (open_tx, open_rx) = sync_channel::<export::OpenRequest>(64);
    let (import_id_tx, import_id_rx) = channel::<u128>();
    let (export_id_tx, export_id_rx) = channel::<u128>();
    let open = |name: &str| {
        Bus::open(&config.swarm, name).map_err(|e| RunError::failed("opening the bus", e))
    };
    let (session_ref, published_ref) = (&session, &published_here);
    let (imported, exported) = std::thread::scope(|s| {
        let import = s.spawn(move || {
            let result = (|| {
                let bus = open("bridge-in")?;
                bus.cleanup_dead_nodes();
                let _ = import_id_tx.send(bus.node_id());
                let export_node = export_id_rx
                    .recv()
                    .map_err(|_| RunError::Failed("the export did not start".into()))?;
                import::run(
                    config,
                    &bus,
                    session_ref,
                    export_node,
                    published_ref,
                    tx,
                    &rx,
                    open_tx,
                    stop,
                )
            })();
            stop.set();
            result
        });
        let export = s.spawn(move || {
            let result = (|| {
                let bus = open("bridge-out")?;
                let _ = export_id_tx.send(bus.node_id());
                let import_node = import_id_rx
                    .recv()
                    .map_err(|_| RunError::Failed("the import did not start".into()))?;
                export::run(
                    config,
                    &bus,
                    session_ref,
                    import_node,
                    published_ref,
                    to_import,
                    &open_rx,
                    stop,
                )
            })();
            stop.set();
            result
        });
        let panicked = || RunError::Failed("a bridge thread panicked".into());
        (
            import.join().unwrap_or_else(|_| Err(panicked())),
            export.join().unwrap_or_else(|_| Err(panicked())),
        )
    });
    let closed = session.close().wait();
    let (imported, exported) = (imported?, exported?);
    let sum = |m: &std::collections::BTreeMap<String, u64>| m.values().sum::<u64>();
    say!(
        "echelon-bridge: stopped: {} samples brought out on {} topics, {} brought in on {} topics, {} refused, {} send errors, {} conflicts",
        sum(&exported.sent),
        exported.sent.len(),
        sum(&imported.published),
        imported.published.len(),
        imported.refused.values().sum::<u64>(),
        exported.send_errors,
        imported.conflicts
    );
    closed.map_err(|e| RunError::Failed(format!("closing the Zenoh session: {e}")))
}
