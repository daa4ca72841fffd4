//! Real-time set-up of the calling thread: SCHED_FIFO, mlockall and CPU
//! affinity. Missing privileges are warnings, not errors.

use serde::Serialize;

/// What real-time set-up obtained.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize)]
pub struct RtSetup {
    /// SCHED_FIFO obtained.
    pub sched_fifo: bool,
    /// Memory locked (mlockall): no page faults in the loop.
    pub mlockall: bool,
    /// The thread is pinned to the CPU asked for.
    pub pinned: bool,
    /// Warnings for what could not be obtained.
    pub warnings: Vec<String>,
}

/// Number of CPUs configured on this machine.
pub fn online_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// Whether `cpu` names a CPU of this machine (and fits a `cpu_set_t`).
pub fn cpu_is_valid(cpu: usize) -> bool {
    cpu < online_cpus() && cpu < libc::CPU_SETSIZE as usize
}

/// Asks for SCHED_FIFO at `priority`, locks memory, pins to `cpu`. Call
/// from the thread that will run the loop. Missing privileges give
/// warnings, not errors: the loop then runs without them.
pub fn setup_current_thread(priority: i32, cpu: Option<usize>) -> RtSetup {
    use nix::sched::{CpuSet, sched_setaffinity};
    use nix::sys::mman::{MlockAllFlags, mlockall};
    use nix::unistd::Pid;

    let mut r = RtSetup::default();
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a
    // valid, initialised sched_param; nix has no wrapper for it.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        r.sched_fifo = true;
    } else {
        r.warnings.push(format!(
            "SCHED_FIFO priority {priority} refused ({}): running without real-time priority; run as root, grant CAP_SYS_NICE (setcap cap_sys_nice+ep) or raise `ulimit -r`",
            std::io::Error::last_os_error()
        ));
    }
    match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        Ok(()) => r.mlockall = true,
        Err(e) => r.warnings.push(format!(
            "mlockall refused ({e}): page faults may delay the loop"
        )),
    }
    if let Some(c) = cpu.filter(|c| !cpu_is_valid(*c)) {
        r.warnings.push(format!(
            "CPU {c} does not exist on this machine (0..{}): not pinned",
            online_cpus()
        ));
    }
    if let Some(c) = cpu.filter(|c| cpu_is_valid(*c)) {
        let mut set = CpuSet::new();
        let pinned = set
            .set(c)
            .and_then(|()| sched_setaffinity(Pid::from_raw(0), &set));
        match pinned {
            Ok(()) => r.pinned = true,
            Err(e) => r
                .warnings
                .push(format!("CPU affinity to core {c} refused ({e})")),
        }
    }
    r
}
