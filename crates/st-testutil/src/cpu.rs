//! CPU-time clocks for benchmarks: on a shared, noisy machine the CPU time a piece of work took
//! is steadier than its wall time.

/// CPU seconds this process has used (all threads, user and system); NaN where the platform has
/// no such clock.
#[must_use]
pub fn process_seconds() -> f64 {
    cpu_time::ProcessTime::try_now().map_or(f64::NAN, |t| t.as_duration().as_secs_f64())
}

/// CPU seconds the calling thread has run (Linux's scheduler statistics, nanoseconds); NaN where
/// they are unavailable.
#[must_use]
pub fn thread_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clocks_advance_with_work() {
        let (p0, t0) = (process_seconds(), thread_seconds());
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(i);
        }
        std::hint::black_box(x);
        let (p1, t1) = (process_seconds(), thread_seconds());
        assert!(p1 > p0, "process clock {p0} -> {p1}");
        if cfg!(target_os = "linux") {
            assert!(t1 > t0, "thread clock {t0} -> {t1}");
        }
    }
}
