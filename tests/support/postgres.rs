//! A PostgreSQL server of the tests' own, from the machine's binaries
//! (`SVED_PG_BINDIR`, else the newest `/usr/lib/postgresql/*/bin`): a
//! cluster made by `initdb` in a temporary directory, on a free loopback
//! port, trusting local connections. [`shared`] is one per test binary, a
//! fresh database per test ([`Postgres::database`]); a test that stops the
//! server starts one of its own ([`Postgres::start`]).
//!
//! The server runs under a small shell that waits on a pipe from this
//! process: when the test binary exits (however it exits) the pipe closes
//! and the shell stops the server (fast shutdown) and removes its files.
//! As root, the server runs as the `postgres` user (initdb refuses root).
#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The watcher: starts postgres, waits on stdin; "keep" stops it and keeps
/// the files, end of input (this process gone) stops it and removes them.
const WATCHER: &str = r#"
"$0/postgres" -D "$1/data" -p "$2" -k "$1" -c listen_addresses=127.0.0.1 -c max_connections=200 \
    >>"$1/postgres.log" 2>&1 &
pid=$!
read cmd
kill -INT "$pid"
wait "$pid"
[ "$cmd" = keep ] || rm -rf "$1"
"#;

/// A running (or stopped) PostgreSQL server of the tests.
pub struct Postgres {
    bin: PathBuf,
    dir: PathBuf,
    /// Its port on 127.0.0.1.
    pub port: u16,
    owner: Option<(u32, u32)>,
    watcher: Option<(Child, ChildStdin)>,
    databases: AtomicU32,
}

static SHARED: OnceLock<Postgres> = OnceLock::new();

/// A new, empty database of the [`shared`] cluster, from async code (the
/// cluster starts on first use, and psql blocks: off the runtime); its URL.
pub async fn fresh_database() -> String {
    tokio::task::spawn_blocking(|| shared().database())
        .await
        .expect("database")
}

/// The test binary's server (started on first use).
pub fn shared() -> &'static Postgres {
    SHARED.get_or_init(Postgres::start)
}

fn bindir() -> PathBuf {
    if let Ok(dir) = std::env::var("SVED_PG_BINDIR") {
        return PathBuf::from(dir);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .expect("PostgreSQL binaries in /usr/lib/postgresql (or SVED_PG_BINDIR)")
        .filter_map(|e| e.ok().map(|e| e.path().join("bin")))
        .filter(|p| p.join("initdb").exists())
        .collect();
    found.sort_by_key(|p| {
        let v = p
            .parent()
            .and_then(Path::file_name)
            .and_then(|v| v.to_str());
        v.and_then(|v| v.parse::<u32>().ok()).unwrap_or(0)
    });
    found.pop().expect("initdb under /usr/lib/postgresql/*/bin")
}

/// The `postgres` user's (uid, gid) when this process is root.
fn owner() -> Option<(u32, u32)> {
    let id = |args: &[&str]| -> u32 {
        let out = Command::new("id").args(args).output().expect("id");
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .expect("an id")
    };
    (id(&["-u"]) == 0).then(|| (id(&["-u", "postgres"]), id(&["-g", "postgres"])))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

impl Postgres {
    /// Makes a cluster and starts its server.
    pub fn start() -> Postgres {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("sved-pg-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("postgres dir");
        let owner = owner();
        if let Some((uid, gid)) = owner {
            std::os::unix::fs::chown(&dir, Some(uid), Some(gid)).expect("chown");
        }
        let mut pg = Postgres {
            bin: bindir(),
            dir,
            port: free_port(),
            owner,
            watcher: None,
            databases: AtomicU32::new(0),
        };
        let out = pg
            .command("initdb")
            .args([
                "-U",
                "sved",
                "--auth=trust",
                "-E",
                "UTF8",
                "--no-sync",
                "-D",
            ])
            .arg(pg.dir.join("data"))
            .output()
            .expect("initdb");
        assert!(
            out.status.success(),
            "initdb: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        pg.launch();
        pg
    }

    fn command(&self, program: &str) -> Command {
        self.as_owner(Command::new(self.bin.join(program)))
    }

    /// `c`, run as the cluster's owner (the `postgres` user, as root).
    fn as_owner(&self, mut c: Command) -> Command {
        if let Some((uid, gid)) = self.owner {
            std::os::unix::process::CommandExt::uid(&mut c, uid);
            std::os::unix::process::CommandExt::gid(&mut c, gid);
        }
        c
    }

    /// Starts the server (again) and waits until it accepts connections.
    pub fn launch(&mut self) {
        assert!(self.watcher.is_none(), "already running");
        let mut child = Command::new("sh");
        child
            .arg("-c")
            .arg(WATCHER)
            .arg(&self.bin)
            .arg(&self.dir)
            .arg(self.port.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        let mut child = self.as_owner(child).spawn().expect("start postgres");
        let stdin = child.stdin.take().expect("piped");
        self.watcher = Some((child, stdin));
        let deadline = Instant::now() + Duration::from_secs(60);
        while !self.ready() {
            assert!(
                Instant::now() < deadline,
                "postgres did not start; see {}/postgres.log",
                self.dir.display()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn ready(&self) -> bool {
        self.command("pg_isready")
            .args(["-q", "-h", "127.0.0.1", "-p", &self.port.to_string()])
            .status()
            .is_ok_and(|s| s.success())
    }

    /// Stops the server (fast shutdown), keeping its files.
    pub fn stop(&mut self) {
        if let Some((mut child, mut stdin)) = self.watcher.take() {
            let _ = stdin.write_all(b"keep\n");
            drop(stdin);
            let _ = child.wait();
        }
    }

    /// A cluster of its own started off the async runtime (its start and
    /// its waits block).
    pub async fn start_off_runtime() -> Postgres {
        tokio::task::spawn_blocking(Postgres::start)
            .await
            .expect("start postgres")
    }

    /// [`stop`](Self::stop) (`running` false) or [`launch`](Self::launch)
    /// (true), off the async runtime: servers of the same test keep
    /// running meanwhile.
    pub async fn set_running(mut self, running: bool) -> Postgres {
        tokio::task::spawn_blocking(move || {
            match running {
                true => self.launch(),
                false => self.stop(),
            }
            self
        })
        .await
        .expect("stop or launch postgres")
    }

    /// The URL of database `name`.
    pub fn url(&self, name: &str) -> String {
        format!("postgres://sved@127.0.0.1:{}/{name}", self.port)
    }

    /// Runs `sql` in database `db` with psql; its output.
    pub fn psql(&self, db: &str, sql: &str) -> String {
        let out = self
            .command("psql")
            .args(["-X", "-A", "-t", "-v", "ON_ERROR_STOP=1", "-h", "127.0.0.1"])
            .args([
                "-p",
                &self.port.to_string(),
                "-U",
                "sved",
                "-d",
                db,
                "-c",
                sql,
            ])
            .output()
            .expect("psql");
        assert!(
            out.status.success(),
            "psql {sql}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).trim().to_string()
    }

    /// A new, empty database; its URL.
    pub fn database(&self) -> String {
        let n = self.databases.fetch_add(1, Ordering::Relaxed);
        let name = format!("test_{n}");
        self.psql("postgres", &format!("CREATE DATABASE {name}"));
        self.url(&name)
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        // End of input: the watcher stops the server and removes its files.
        if let Some((mut child, stdin)) = self.watcher.take() {
            drop(stdin);
            let _ = child.wait();
        }
    }
}
