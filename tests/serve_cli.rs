//! `sved serve` flags that only the binary has: runtime threads and their CPUs.

mod common;

use common::ServerProcess;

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

#[tokio::test]
async fn pinned_workers_each_get_one_cpu_round_robin() {
    let allowed = own_cpus();
    let workers = 3;
    let server = ServerProcess::start(&["--workers", "3", "--pin-workers"]);
    let health = reqwest::get(format!("{}/healthz", server.base))
        .await
        .unwrap();
    assert_eq!(health.status(), 200);
    let mut pinned: Vec<usize> = threads_cpus(server.pid(), "tokio-rt-worker")
        .into_iter()
        .filter(|cpus| cpus.len() == 1)
        .map(|cpus| cpus[0])
        .collect();
    pinned.sort_unstable();
    let mut expected: Vec<usize> = (0..workers).map(|i| allowed[i % allowed.len()]).collect();
    expected.sort_unstable();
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
    let threads = threads_cpus(server.pid(), "tokio-rt-worker");
    assert!(threads.len() >= 2, "{threads:?}");
    assert!(threads.iter().all(|cpus| *cpus == allowed), "{threads:?}");
}
