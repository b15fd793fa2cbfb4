//! `sved serve` flags that only the binary has: runtime threads and their
//! CPUs, and boolean flags set from the environment.

use crate::support::{ServerProcess, sved};

/// CPUs of a `Cpus_allowed_list` value such as `0-1,4`.
fn cpu_list(list: &str) -> Vec<usize> {
    list.trim()
        .split(',')
        .flat_map(|part| {
            let (a, b) = part.split_once('-').unwrap_or((part, part));
            a.parse::<usize>().unwrap()..=b.parse::<usize>().unwrap()
        })
        .collect()
}

/// The allowed CPUs of every thread of `pid` named `comm`.
fn threads_cpus(pid: u32, comm: &str) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let dir = task.unwrap().path();
        let name = std::fs::read_to_string(dir.join("comm")).unwrap_or_default();
        if name.trim() != comm {
            continue;
        }
        let status = std::fs::read_to_string(dir.join("status")).unwrap();
        let list = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .expect("Cpus_allowed_list");
        out.push(cpu_list(list));
    }
    out
}

fn own_cpus() -> Vec<usize> {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    cpu_list(
        status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap(),
    )
}

/// Polls `probe` every 10 ms until `done` holds of it (at most 10 s) and
/// returns its last value: a worker thread takes its name, and then its CPU,
/// only once it first runs, which on a busy machine can be after the server
/// has answered.
fn settle<T>(mut probe: impl FnMut() -> T, done: impl Fn(&T) -> bool) -> T {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    loop {
        let value = probe();
        if done(&value) || std::time::Instant::now() > deadline {
            return value;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// The workers' CPU sets once `n` workers have started (and a moment more,
/// for a binding that comes just after a worker takes its name).
fn started_workers(pid: u32, n: usize) -> Vec<Vec<usize>> {
    settle(|| threads_cpus(pid, "tokio-rt-worker"), |t| t.len() >= n);
    std::thread::sleep(std::time::Duration::from_millis(100));
    threads_cpus(pid, "tokio-rt-worker")
}

#[tokio::test]
async fn pinned_workers_each_get_one_cpu_round_robin() {
    let allowed = own_cpus();
    let workers = 3;
    let server = ServerProcess::start(&["--workers", "3", "--pin-workers"]);
    let health = reqwest::get(format!("{}/healthz", server.base))
        .await
        .unwrap();
    assert_eq!(health.status(), 200);
    let mut expected: Vec<usize> = (0..workers).map(|i| allowed[i % allowed.len()]).collect();
    expected.sort_unstable();
    let pinned_cpus = || {
        let mut pinned: Vec<usize> = threads_cpus(server.pid(), "tokio-rt-worker")
            .into_iter()
            .filter(|cpus| cpus.len() == 1)
            .map(|cpus| cpus[0])
            .collect();
        pinned.sort_unstable();
        pinned
    };
    let pinned = settle(pinned_cpus, |p| p.len() >= workers);
    if allowed.len() > 1 {
        assert_eq!(pinned, expected, "one CPU per worker, dealt round-robin");
    } else {
        // On one CPU every thread has exactly it: at least the workers.
        assert!(pinned.len() >= workers, "{pinned:?}");
    }
}

#[tokio::test]
async fn unpinned_workers_keep_every_cpu() {
    let allowed = own_cpus();
    let server = ServerProcess::start(&["--workers", "2"]);
    let health = reqwest::get(format!("{}/healthz", server.base))
        .await
        .unwrap();
    assert_eq!(health.status(), 200);
    let threads = started_workers(server.pid(), 2);
    assert!(threads.len() >= 2, "{threads:?}");
    assert!(threads.iter().all(|cpus| *cpus == allowed), "{threads:?}");
}

/// How many of the server's 2 workers are bound to one CPU: waited for
/// when they should be (`pinned`), else looked at once both have started.
fn pinned_workers(server: &ServerProcess, pinned: bool) -> usize {
    let count = |t: &Vec<Vec<usize>>| t.iter().filter(|cpus| cpus.len() == 1).count();
    let threads = if pinned {
        settle(
            || threads_cpus(server.pid(), "tokio-rt-worker"),
            |t| count(t) >= 2,
        )
    } else {
        started_workers(server.pid(), 2)
    };
    count(&threads)
}

#[tokio::test]
async fn boolean_environment_fallbacks_take_the_usual_spellings() {
    // On one CPU every thread is "pinned": nothing to tell apart.
    if own_cpus().len() < 2 {
        return;
    }
    let spellings = [("1", true), ("true", true), ("yes", true), ("on", true)]
        .into_iter()
        .chain([
            ("0", false),
            ("false", false),
            ("no", false),
            ("off", false),
        ]);
    for (value, on) in spellings {
        let server =
            ServerProcess::start_with_env(&["--workers", "2"], &[("SVED_PIN_WORKERS", value)]);
        let health = reqwest::get(format!("{}/healthz", server.base))
            .await
            .unwrap();
        assert_eq!(health.status(), 200);
        let expected = if on { 2 } else { 0 };
        assert_eq!(
            pinned_workers(&server, on),
            expected,
            "SVED_PIN_WORKERS={value}"
        );
    }
}

#[test]
fn a_boolean_environment_value_that_is_none_is_refused_by_name() {
    let out = sved()
        .args(["serve", "--no-demo", "--listen", "127.0.0.1:0"])
        .env("SVED_PIN_WORKERS", "maybe")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--pin-workers") && err.contains("maybe"),
        "{err}"
    );
}

#[tokio::test]
async fn sved_demo_from_the_environment_takes_one_and_zero() {
    for (value, sessions) in [("0", 0), ("1", 1)] {
        let mut cmd = sved();
        cmd.args(["serve", "--listen", "127.0.0.1:0"])
            .env("RUST_LOG", "warn")
            .env("SVED_DEMO", value)
            .stderr(std::process::Stdio::null());
        let (mut child, base) = crate::support::spawn_server(&mut cmd);
        let list: serde_json::Value = reqwest::get(format!("{base}/v1/sessions"))
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let _ = child.kill();
        let _ = child.wait();
        let n = list.as_array().map_or(usize::MAX, Vec::len);
        assert_eq!(n, sessions, "SVED_DEMO={value}: {list}");
    }
}
