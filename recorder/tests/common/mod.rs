//! Shared pieces of the recorder's process tests: a fake swarm (publishers of every kind for a
//! few vehicles and a flow-controlled clock) and a guard that kills and reaps the recorder
//! child even when a test panics.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use echelon_bus::{self, Bus, CLOCK_SOURCE, Publisher, Subscriber, TopicKind, WaitOutcome, Waiter};
use echelon_messages::{Command as Cmd, Pose, Reference, Status, Tick, Truth};

/// The vehicles of the fake swarm (those of the built-in scenario `section-4`).
pub const VEHICLES: [&str; 3] = ["leader", "f1", "f2"];
/// The observer name the recorder acknowledges under.
pub const OBSERVER: &str = "rec";

/// A unique swarm name for `test` (at most 32 characters).
pub fn swarm_name(test: &str) -> String {
    let mut s = format!("{test}-{}", std::process::id());
    s.truncate(32);
    s
}

/// A fresh folder under the target's temp dir.
pub fn temp_dir(test: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(swarm_name(test));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// The recorder child: killed (SIGKILL) and reaped on drop unless already waited for.
pub struct RecorderChild {
    pub child: Option<Child>,
    pub command: String,
}

impl RecorderChild {
    pub fn spawn(swarm: &str, out: &Path, extra: &[&str]) -> Self {
        let exe = env!("CARGO_BIN_EXE_echelon-recorder");
        let mut cmd = Command::new(exe);
        cmd.args(["--swarm", swarm, "--out"])
            .arg(out)
            .args(["--observer-name", OBSERVER, "--scenario", "section-4"])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let command = format!("{cmd:?}");
        let child = cmd.spawn().unwrap_or_else(|e| panic!("{command}: {e}"));
        Self {
            child: Some(child),
            command,
        }
    }

    /// Reads the child's stdout until its "recording" line (it has subscribed to everything
    /// that existed when it started); panics after `timeout` or if it exits first.
    pub fn wait_ready(&mut self, timeout: Duration) {
        use std::io::BufRead;
        let stdout = self
            .child
            .as_mut()
            .and_then(|c| c.stdout.take())
            .expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let deadline = Instant::now() + timeout;
        loop {
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(line) if line.contains("recording swarm") => return,
                Ok(_) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    let (status, out) = self.wait(Duration::from_secs(5));
                    panic!(
                        "{} exited before it was ready: {status}\n{out}",
                        self.command
                    );
                }
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            }
            assert!(
                Instant::now() < deadline,
                "{} not ready in {timeout:?}",
                self.command
            );
        }
    }

    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    /// Sends `signal` (libc number).
    pub fn signal(&self, signal: i32) {
        // SAFETY: plain kill(2) on our own child's pid.
        let rc = unsafe { libc::kill(self.pid(), signal) };
        assert_eq!(rc, 0, "kill({}, {signal})", self.pid());
    }

    /// Waits for the exit (at most `timeout`), returning status, stdout and stderr.
    pub fn wait(&mut self, timeout: Duration) -> (std::process::ExitStatus, String) {
        let deadline = Instant::now() + timeout;
        let child = self.child.as_mut().expect("child");
        loop {
            if let Some(status) = child.try_wait().expect("try_wait") {
                let out = self
                    .child
                    .take()
                    .expect("child")
                    .wait_with_output()
                    .expect("output");
                let text = format!(
                    "{}\n{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
                return (status, text);
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit in {timeout:?}",
                self.command
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for RecorderChild {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The known values of `vehicle` (index `v`) in `frame`.
pub fn truth(v: usize, frame: u64) -> Truth {
    let mut t = Truth {
        frame,
        time_s: frame as f64 * 0.02,
        thrust_n: 0.7 + v as f64,
        command_frame: frame,
        flags: if frame < 3 {
            Truth::ON_GROUND
        } else {
            Truth::ARMED
        },
        ..Truth::default()
    };
    t.position_ned_m = [frame as f64 * 0.01, v as f64, -1.5 - 0.001 * frame as f64];
    t.velocity_ned_mps = [0.5, 0.1 * v as f64, 0.0];
    t
}

pub fn pose(v: usize, frame: u64) -> Pose {
    let mut p = Pose {
        frame,
        time_s: frame as f64 * 0.02,
        tracked: 1,
        ..Pose::default()
    };
    p.position_ned_m = [frame as f64 * 0.01 + 0.001, v as f64, -1.5];
    p
}

pub fn cmd(v: usize, frame: u64) -> Cmd {
    Cmd {
        frame,
        time_s: frame as f64 * 0.02,
        thrust_n: 0.76 + 0.01 * v as f64,
        body_rate_body_radps: [0.01 * frame as f64, -0.02, 0.03],
        mode: 1,
        ..Cmd::default()
    }
}

pub fn reference(v: usize, frame: u64) -> Reference {
    let mut r = Reference {
        frame,
        time_s: frame as f64 * 0.02,
        heading_rad: 0.001 * frame as f64,
        generator_on: u8::from(frame > 10),
        e_z_m: 0.1 / (1.0 + frame as f64),
        ..Reference::default()
    };
    r.position_ned_m = [frame as f64 * 0.01 - 0.35, v as f64 - 0.35, -1.2];
    r.ref_position_ned_m = [frame as f64 * 0.01 - 0.35, v as f64 - 0.35, -1.2];
    r.e1_m = [0.01 * v as f64, -0.01];
    r
}

pub fn status(v: usize, frame: u64) -> Status {
    Status {
        frame,
        time_s: frame as f64 * 0.02,
        frames_received: frame + 1,
        state: if frame > 10 { 2 } else { 1 },
        role: u8::from(v > 0),
        formation_started: u8::from(frame > 10),
        ..Status::default()
    }
}

/// Publishers for every kind of every vehicle, a clock, and the recorder's acknowledgements.
pub struct FakeSwarm {
    pub truth: Vec<Publisher<Truth>>,
    pub pose: Vec<Publisher<Pose>>,
    pub cmd: Vec<Publisher<Cmd>>,
    pub reference: Vec<Publisher<Reference>>,
    pub status: Vec<Publisher<Status>>,
    pub clock: Publisher<Tick>,
    pub acks: Subscriber<Tick>,
    pub waiter: Waiter,
    pub last_ack: Option<u64>,
    // Last: dropped after its ports.
    pub bus: Bus,
}

impl FakeSwarm {
    pub fn new(swarm: &str) -> Self {
        let bus = Bus::open(swarm, "fake-swarm").expect("bus");
        let truth = VEHICLES
            .iter()
            .map(|v| bus.publisher(v, TopicKind::Truth).expect("pub"))
            .collect();
        let pose = VEHICLES
            .iter()
            .map(|v| bus.publisher(v, TopicKind::Pose).expect("pub"))
            .collect();
        let cmd = VEHICLES
            .iter()
            .map(|v| bus.publisher(v, TopicKind::Cmd).expect("pub"))
            .collect();
        let reference = VEHICLES[1..]
            .iter()
            .map(|v| bus.publisher(v, TopicKind::Reference).expect("pub"))
            .collect();
        let status = VEHICLES
            .iter()
            .map(|v| bus.publisher(v, TopicKind::Status).expect("pub"))
            .collect();
        let clock = bus
            .publisher(CLOCK_SOURCE, TopicKind::Frame)
            .expect("clock");
        let acks = bus.subscriber(OBSERVER, TopicKind::Frame).expect("acks");
        let mut waiter = Waiter::new().expect("waiter");
        waiter.attach(&acks).expect("attach");
        Self {
            truth,
            pose,
            cmd,
            reference,
            status,
            clock,
            acks,
            waiter,
            last_ack: None,
            bus,
        }
    }

    /// Publishes every vehicle's messages of `frame`, then the tick.
    pub fn publish_frame(&mut self, frame: u64) {
        for (v, p) in self.truth.iter_mut().enumerate() {
            p.publish(&truth(v, frame)).expect("truth");
        }
        for (v, p) in self.pose.iter_mut().enumerate() {
            p.publish(&pose(v, frame)).expect("pose");
        }
        for (v, p) in self.cmd.iter_mut().enumerate() {
            p.publish(&cmd(v, frame)).expect("cmd");
        }
        for (v, p) in self.reference.iter_mut().enumerate() {
            p.publish(&reference(v + 1, frame)).expect("reference");
        }
        for (v, p) in self.status.iter_mut().enumerate() {
            p.publish(&status(v, frame)).expect("status");
        }
        let tick = Tick {
            frame,
            time_s: frame as f64 * 0.02,
            lockstep: 1,
            ..Tick::default()
        };
        self.clock.publish(&tick).expect("tick");
    }

    /// Waits until the recorder acknowledged `frame` (panics after `timeout`).
    pub fn wait_ack(&mut self, frame: u64, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(a) = self.acks.latest() {
                self.last_ack = Some(a.frame);
            }
            if self.last_ack.is_some_and(|a| a >= frame) {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "no acknowledgement of frame {frame} (last {:?})",
                self.last_ack
            );
            let outcome = self.waiter.wait(Duration::from_millis(50)).expect("wait");
            assert_ne!(outcome, WaitOutcome::Interrupted);
        }
    }
}

/// Removes the swarm's namespace (every process of it must have exited).
pub fn cleanup(swarm: &str) {
    if let Err(e) = echelon_bus::remove_swarm_namespace(swarm) {
        eprintln!("cleanup of {swarm}: {e}");
    }
}
