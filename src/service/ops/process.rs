//! What the operating system says of this process and machine (Linux `/proc`):
//! CPU time and resident memory for `/metrics` (`process_cpu_seconds_total`,
//! `process_resident_memory_bytes`, the names Prometheus clients use), and the
//! machine's busy time and this process's scheduling policy, which `sved
//! load` reads to say what limits a figure.
//! Elsewhere, or if `/proc` cannot be read, these are `None`.

// Without the command line (the machine's busy time and the scheduling policy are read by `sved load`), parts are unused.
#![cfg_attr(not(feature = "cli"), allow(dead_code))]

/// `/proc` reports times in USER_HZ, which the kernel ABI fixes at 100.
const USER_HZ: f64 = 100.0;

/// Field `k` (numbered from 1 as in `man 5 proc`; 3 or more) of a
/// `/proc/PID/stat` text, parsed. The command name (field 2) may hold spaces
/// and parentheses: fields are counted after its closing parenthesis.
fn stat_field<T: std::str::FromStr>(stat: &str, k: usize) -> Option<T> {
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(k.checked_sub(3)?)?.parse().ok()
}

/// CPU seconds (user + system, all threads, exited ones included) of the
/// process whose `/proc/PID/stat` text is `stat` (utime and stime: fields 14, 15).
fn cpu_seconds_of(stat: &str) -> Option<f64> {
    let utime: f64 = stat_field(stat, 14)?;
    let stime: f64 = stat_field(stat, 15)?;
    Some((utime + stime) / USER_HZ)
}

/// CPU seconds this process has used.
pub fn cpu_seconds() -> Option<f64> {
    cpu_seconds_of(&std::fs::read_to_string("/proc/self/stat").ok()?)
}

/// Resident memory of this process, bytes (`VmRSS` of `/proc/self/status`).
pub fn resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The machine's CPU time so far, seconds over all cores: (busy, total),
/// from the first line of `/proc/stat` text (idle and iowait are not busy;
/// steal is, as far as this machine can tell).
fn machine_of(stat: &str) -> Option<(f64, f64)> {
    let line = stat.lines().next()?.strip_prefix("cpu ")?;
    let v: Vec<f64> = line
        .split_whitespace()
        .take(8)
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    if v.len() < 5 {
        return None;
    }
    let total: f64 = v.iter().sum();
    let idle = v[3] + v[4];
    Some(((total - idle) / USER_HZ, total / USER_HZ))
}

/// The machine's (busy, total) CPU seconds so far, over all cores.
pub fn machine() -> Option<(f64, f64)> {
    machine_of(&std::fs::read_to_string("/proc/stat").ok()?)
}

/// The scheduling policy of the process whose `/proc/PID/stat` text is
/// `stat`: `normal`, `batch`, `idle`, or `SCHED_FIFO`/`SCHED_RR` with its
/// real-time priority (fields 41 and 40, `man 5 proc`).
fn scheduling_of(stat: &str) -> Option<String> {
    let priority: u32 = stat_field(stat, 40)?;
    let policy: u32 = stat_field(stat, 41)?;
    Some(match policy {
        0 => "normal".into(),
        1 => format!("SCHED_FIFO {priority}"),
        2 => format!("SCHED_RR {priority}"),
        3 => "batch".into(),
        5 => "idle".into(),
        6 => "deadline".into(),
        p => format!("policy {p}"),
    })
}

/// This process's scheduling policy (see `scheduling_of`); threads
/// inherit it from the process started under `chrt`.
pub fn scheduling() -> Option<String> {
    scheduling_of(&std::fs::read_to_string("/proc/self/stat").ok()?)
}

/// Whether a policy named by [`scheduling`] is a real-time one, which runs
/// before any normal thread that wants the same core.
pub fn is_realtime(policy: &str) -> bool {
    policy.starts_with("SCHED_FIFO") || policy.starts_with("SCHED_RR")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_is_read_after_a_command_name_with_spaces_and_parentheses() {
        let stat = "4242 (a (b) c) S 1 4242 4242 0 -1 4194560 100 0 0 0 250 75 0 0 20 0 3 0";
        assert_eq!(cpu_seconds_of(stat), Some(3.25));
        assert_eq!(cpu_seconds_of("garbage"), None);
    }

    #[test]
    fn machine_busy_leaves_out_idle_and_iowait() {
        let stat = "cpu  100 10 50 800 40 0 20 5 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n";
        // user nice system idle iowait irq softirq steal
        assert_eq!(machine_of(stat), Some((1.85, 10.25)));
        assert_eq!(machine_of("intr 1 2 3"), None);
    }

    #[test]
    fn scheduling_policy_and_priority_are_fields_41_and_40() {
        // 52 fields; after the name: state is 3, rt_priority 40, policy 41.
        let fields = |priority: u32, policy: u32| {
            let mut v: Vec<String> = (4..=52).map(|k| k.to_string()).collect();
            v[40 - 4] = priority.to_string();
            v[41 - 4] = policy.to_string();
            format!("77 (x) y) S {}", v.join(" "))
        };
        assert_eq!(scheduling_of(&fields(0, 0)).as_deref(), Some("normal"));
        assert_eq!(
            scheduling_of(&fields(10, 1)).as_deref(),
            Some("SCHED_FIFO 10")
        );
        assert_eq!(scheduling_of(&fields(3, 2)).as_deref(), Some("SCHED_RR 3"));
        assert!(is_realtime("SCHED_FIFO 10") && !is_realtime("normal"));
        assert_eq!(scheduling_of("77 (x) S 1 2"), None);
    }

    #[test]
    fn this_process_reads_its_own_numbers() {
        if std::path::Path::new("/proc/self/stat").exists() {
            assert!(scheduling().is_some());
            assert!(cpu_seconds().is_some_and(|s| s >= 0.0));
            assert!(resident_bytes().is_some_and(|b| b > 0));
            let (busy, total) = machine().expect("/proc/stat");
            assert!(0.0 <= busy && busy <= total);
        }
    }
}
