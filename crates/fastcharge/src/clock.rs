//! Step timing: wall time, and the calling thread's CPU time. On a shared machine a step's
//! wall time includes whatever the OS ran in between (another process, the other worker
//! thread); its CPU time is what the step itself computed, the figure a dedicated BMS core
//! would see. Both are reported, so a slow step can be told from a preempted one.

use std::time::Instant;

/// Started on a step; [`StepClock::ms`] reads both clocks.
#[derive(Clone, Copy, Debug)]
pub struct StepClock {
    wall: Instant,
    cpu_s: f64,
}

impl StepClock {
    pub fn start() -> Self {
        Self {
            wall: Instant::now(),
            cpu_s: thread_cpu_s(),
        }
    }

    /// (wall, thread CPU) since the start, ms.
    pub fn ms(&self) -> (f64, f64) {
        let wall = self.wall.elapsed().as_secs_f64() * 1e3;
        let cpu = ((thread_cpu_s() - self.cpu_s) * 1e3).max(0.0);
        (wall, cpu)
    }
}

/// CPU time of the calling thread, s (POSIX `CLOCK_THREAD_CPUTIME_ID`; by hand because the
/// one call needs no crate beyond libc, which the tree has already).
#[cfg(unix)]
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer to a local
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        0.0
    }
}

/// Elsewhere no thread clock is read: CPU times are reported as 0.
#[cfg(not(unix))]
pub fn thread_cpu_s() -> f64 {
    0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Busy work advances the thread's CPU clock by about its wall time; sleeping does not.
    #[test]
    fn cpu_time_counts_work_not_sleep() {
        let c = StepClock::start();
        std::thread::sleep(std::time::Duration::from_millis(30));
        let (wall, cpu) = c.ms();
        assert!(wall >= 29.0 && cpu < 10.0, "wall {wall} ms, cpu {cpu} ms");
        let c = StepClock::start();
        let mut x = 0.0f64;
        while c.ms().0 < 20.0 {
            x = (x + 1.0).sqrt();
        }
        let (wall, cpu) = c.ms();
        assert!(
            x > 0.0 && cpu > 0.2 * wall && cpu <= wall + 1.0,
            "wall {wall} ms, cpu {cpu} ms"
        );
    }
}
