//! Where a swarm's processes run: CPU affinity, set once on the launching process and inherited
//! by every process it starts.
//!
//! A lockstep frame is a chain of wake-ups (mocap -> brain -> plant -> mocap). Between two vCPUs
//! of these machines a wake-up costs about 30 µs (the VM's inter-processor interrupt; one bus
//! hop across vCPUs in `BENCHMARKS.md`), on one vCPU about 3 µs. A small swarm therefore runs
//! several times faster with all its processes on one vCPU, and a large one faster spread out,
//! where brains and plants of different vehicles run in parallel. Measured with
//! `echelon-bench lockstep N --cpus 1` against `--cpus all` (simulated s per wall s):
//! 1 vehicle 676 against 186, 2: 342 / 255, 4: 136 / 113, 8: 50 / 73, 16: 22 / 31.
//! So [`CpuPlacement::Auto`] pins lockstep swarms of up to [`PIN_UP_TO_VEHICLES`] vehicles to one
//! vCPU and leaves everything else to the scheduler. Real time is never pinned by `Auto`: there
//! the frame period, not the wake-up chain, sets the pace, and spreading out keeps frames on
//! time.

use core::fmt;
use std::str::FromStr;

use echelon_core::scenario::ClockMode;

/// Largest lockstep swarm that [`CpuPlacement::Auto`] puts on one vCPU (measured: see the module
/// doc).
pub const PIN_UP_TO_VEHICLES: usize = 4;

/// Which CPUs a swarm's processes may run on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CpuPlacement {
    /// One vCPU for small lockstep swarms, otherwise the scheduler decides (module doc).
    Auto,
    /// The scheduler decides (every CPU this process may use).
    All,
    /// These CPUs.
    Cpus(Vec<usize>),
}

/// The placement as `--cpus` takes it: `auto`, `all` or CPU numbers (`0,1`).
impl fmt::Display for CpuPlacement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Auto => f.write_str("auto"),
            Self::All => f.write_str("all"),
            Self::Cpus(cpus) => {
                for (i, c) in cpus.iter().enumerate() {
                    if i > 0 {
                        f.write_str(",")?;
                    }
                    write!(f, "{c}")?;
                }
                Ok(())
            }
        }
    }
}

/// A `--cpus` value that is neither `auto`, `all` nor a list of CPU numbers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParsePlacementError(String);

impl fmt::Display for ParsePlacementError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:?} is not a CPU placement: expected \"auto\", \"all\" or CPU numbers like \"1\" or \"0,1\"",
            self.0
        )
    }
}

impl std::error::Error for ParsePlacementError {}

impl FromStr for CpuPlacement {
    type Err = ParsePlacementError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "auto" => Ok(Self::Auto),
            "all" => Ok(Self::All),
            list => {
                let cpus: Result<Vec<usize>, _> =
                    list.split(',').map(|c| c.trim().parse::<usize>()).collect();
                match cpus {
                    Ok(c) if !c.is_empty() && c.iter().all(|&c| c < libc::CPU_SETSIZE as usize) => {
                        Ok(Self::Cpus(c))
                    }
                    _ => Err(ParsePlacementError(s.to_string())),
                }
            }
        }
    }
}

impl CpuPlacement {
    /// The CPUs to pin to for a swarm of `vehicles` in `clock` mode, or `None` to leave the
    /// affinity as it is. `Auto` picks one of the CPUs this process may use by its process id,
    /// so that several swarms started at once (parallel tests) spread over the machine.
    pub fn resolve(&self, clock: ClockMode, vehicles: usize) -> Option<Vec<usize>> {
        match self {
            Self::All => None,
            Self::Cpus(c) => Some(c.clone()),
            Self::Auto if clock == ClockMode::Lockstep && vehicles <= PIN_UP_TO_VEHICLES => {
                let allowed = allowed_cpus();
                let pick = std::process::id() as usize % allowed.len().max(1);
                allowed.get(pick).map(|&c| vec![c])
            }
            Self::Auto => None,
        }
    }
}

/// The CPUs the calling process may run on, ascending.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity writes at most
    // size_of::<cpu_set_t>() bytes into it; CPU_ISSET reads inside it for i < CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&i| libc::CPU_ISSET(i, &set))
            .collect()
    }
}

/// Pins the calling thread (and so every process it starts from now on) to `cpus`.
pub fn pin(cpus: &[usize]) -> std::io::Result<()> {
    // SAFETY: as in `allowed_cpus`; CPU_SET writes inside the set for cpu < CPU_SETSIZE
    // (checked), and sched_setaffinity reads exactly size_of::<cpu_set_t>() bytes.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            if c < libc::CPU_SETSIZE as usize {
                libc::CPU_SET(c, &mut set);
            }
        }
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_resolves() {
        assert_eq!("auto".parse(), Ok(CpuPlacement::Auto));
        assert_eq!("all".parse(), Ok(CpuPlacement::All));
        assert_eq!("0, 1".parse(), Ok(CpuPlacement::Cpus(vec![0, 1])));
        for bad in ["", "x", "1,", "-1", "99999"] {
            let e = bad.parse::<CpuPlacement>().unwrap_err().to_string();
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
        let allowed = allowed_cpus();
        assert!(!allowed.is_empty());
        let auto = CpuPlacement::Auto;
        let one = auto.resolve(ClockMode::Lockstep, 1).unwrap();
        assert!(one.len() == 1 && allowed.contains(&one[0]));
        assert_eq!(
            auto.resolve(ClockMode::Lockstep, PIN_UP_TO_VEHICLES + 1),
            None
        );
        assert_eq!(auto.resolve(ClockMode::RealTime, 1), None);
        assert_eq!(CpuPlacement::All.resolve(ClockMode::Lockstep, 1), None);
    }

    #[test]
    fn displays_as_cpus_takes_it() {
        for text in ["auto", "all", "1", "0,1"] {
            let placement: Result<CpuPlacement, _> = text.parse();
            assert_eq!(placement.map(|p| p.to_string()).as_deref(), Ok(text));
        }
    }
}
