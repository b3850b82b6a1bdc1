//! Signal set-up: the process, not iceoryx2, owns SIGINT and SIGTERM.

/// Call once, before registering signal handlers with signal-hook. iceoryx2 keeps a process-wide
/// signal handler that it creates lazily, the first time it zeroes a new shared-memory segment
/// (`SignalHandler::call_and_fetch` in iceoryx2-bb-posix's `shared_memory.rs`); creating it
/// installs iceoryx2's own SIGINT/SIGTERM handlers over any installed before, which would leave
/// a process deaf to SIGTERM. Creating it first lets signal-hook install its handler after it,
/// chaining to it. (Read from the 0.10.0 source; not observed in a failing run here.)
pub fn prepare_signal_handling() {
    let _ = iceoryx2_bb_posix::signal::SignalHandler::last_signal();
}
