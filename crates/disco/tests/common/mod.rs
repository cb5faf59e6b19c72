//! What the runner's failure tests share: small physics campaigns, the `disco` program as a
//! user runs it (in the foreground or as a background process killed for real), direct SQL
//! on the database to play a crash's damage, and tmpfs mounts (a full disk, a read-only
//! folder). The tests run as root on the CI machine; elsewhere a mount that is not permitted
//! skips the test with a message (`.ci/run` sets `DISCO_REQUIRE_MOUNT` so that it cannot).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

pub fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("disco")
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A pure-shear campaign named `name` of one job per μ in `mus` on a `discs`-disc sample
/// taken to `eps_t`; `material` is extra `[material]` lines (kn·r is 3.75e10 unless given).
/// The shear runs at 2e-7 per cycle from 200 discs up; smaller samples shear faster, by
/// √(200/N), and as much further, in as many cycles: the slowest rate the responsive
/// boundary's check accepts grows as 1/√N (`disco_dem::engine::stability::boundary_response`).
pub fn campaign(dir: &Path, name: &str, discs: u32, eps_t: f64, mus: &str, material: &str) -> PathBuf {
    let f = dir.join(format!("{name}.toml"));
    let k = (200.0 / f64::from(discs)).sqrt().max(1.0);
    let (rate, eps_t) = (2.0e-7 * k, eps_t * k);
    let material = if material.contains("kn_r") { material.to_string() } else { format!("kn_r = 3.75e10\n{material}") };
    std::fs::write(
        &f,
        format!(
            r#"
[campaign]
name = "{name}"
seed = 11
# The settings these tests' rates were chosen with (standard's quarter rate leaves the
# responsive boundary's range on small samples).
fidelity = "draft"
[sample]
distribution = "thesis-1000"
discs = {discs}
[material]
{material}
[extract]
every = 1000
[load_paths.shear]
stages = [{{ name = "shear", strain_rate = {{ e12 = {rate:e} }}, servo = {{ s11 = "sigma_n", s22 = "sigma_n" }}, end = {{ eps_t = {eps_t} }} }}]
[[matrix]]
load_path = "shear"
mu = [{mus}]
"#
        ),
    )
    .unwrap();
    f
}

pub fn disco(args: &[&str]) -> Output {
    Command::new(bin()).args(args).output().unwrap()
}

pub fn ok(args: &[&str]) -> Output {
    let out = disco(args);
    assert!(out.status.success(), "disco {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn json(args: &[&str]) -> Value {
    serde_json::from_slice(&ok(args).stdout).unwrap()
}

/// `disco status --format json` rows.
pub fn status(db: &Path) -> Vec<Value> {
    json(&["status", "--db", s(db), "--format", "json"]).as_array().unwrap().clone()
}

pub fn statuses(db: &Path) -> Vec<String> {
    status(db).iter().map(|r| r["status"].as_str().unwrap().to_string()).collect()
}

pub fn extracts(db: &Path, job: &str) -> Vec<Value> {
    json(&["query", "--db", s(db), "extracts", "--job", job, "--format", "json"]).as_array().unwrap().clone()
}

/// `disco run` of a campaign to its end on a fresh database: the reference extracts per job.
pub fn reference(dir: &Path, campaign: &Path) -> Vec<(String, Vec<Value>)> {
    let db = dir.join(format!("ref-{}.sqlite", campaign.file_stem().unwrap().to_str().unwrap()));
    ok(&["run", s(campaign), "--db", s(&db), "--workers", "1"]);
    status(&db)
        .iter()
        .map(|r| {
            let id = r["job"].as_str().unwrap().to_string();
            let x = extracts(&db, &id);
            (id, x)
        })
        .collect()
}

/// A background `disco` process, killed (SIGKILL) if the test ends without waiting for it.
pub struct Proc {
    pub child: Option<Child>,
    pub stderr_file: PathBuf,
}

impl Proc {
    /// Start `disco args…` with stderr into `<dir>/<tag>.stderr`.
    pub fn start(dir: &Path, tag: &str, args: &[&str]) -> Proc {
        let stderr_file = dir.join(format!("{tag}.stderr"));
        let f = std::fs::File::create(&stderr_file).unwrap();
        let child = Command::new(bin()).args(args).stdout(Stdio::null()).stderr(f).spawn().unwrap();
        Proc { child: Some(child), stderr_file }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill").args([&format!("-{sig}"), &self.pid().to_string()]).status().unwrap().success();
        assert!(ok, "kill -{sig}");
    }

    pub fn running(&mut self) -> bool {
        self.child.as_mut().unwrap().try_wait().unwrap().is_none()
    }

    /// Wait for the exit (at most `limit`): its status.
    pub fn wait(&mut self, limit: Duration) -> std::process::ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.as_mut().unwrap().try_wait().unwrap() {
                self.child = None;
                return st;
            }
            assert!(t0.elapsed() < limit, "disco did not exit within {limit:?}; stderr:\n{}", self.stderr());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn kill9(&mut self) {
        let mut c = self.child.take().unwrap();
        c.kill().unwrap();
        c.wait().unwrap();
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_file).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill").args(["-CONT", &c.id().to_string()]).status();
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Poll `f` every 20 ms until it is true; panic after `limit` with `what`.
pub fn wait_until(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out after {limit:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

/// Run SQL statements on the database directly (playing a crash's damage).
pub fn sql(db: &Path, stmts: &[&str]) {
    rt().block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=rwc", db.display())).await.unwrap();
        for q in stmts {
            sqlx::query(sqlx::AssertSqlSafe(q.to_string())).execute(&mut c).await.unwrap();
        }
        c.close().await.unwrap();
    })
}

/// The integers a query returns (first column).
pub fn sql_ints(db: &Path, q: &str) -> Vec<i64> {
    rt().block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=ro", db.display())).await.unwrap();
        let v: Vec<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(q.to_string())).fetch_all(&mut c).await.unwrap();
        c.close().await.unwrap();
        v
    })
}

/// The rows a query returns, each as its columns' values joined by `|`, exactly: reals by
/// their bits, blobs in hex.
pub fn sql_rows(db: &Path, q: &str) -> Vec<String> {
    rt().block_on(async {
        use sqlx::{Connection, Row, ValueRef};
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=ro", db.display())).await.unwrap();
        let rows = sqlx::query(sqlx::AssertSqlSafe(q.to_string())).fetch_all(&mut c).await.unwrap();
        let out = rows
            .iter()
            .map(|r| {
                (0..r.len())
                    .map(|k| {
                        if r.try_get_raw(k).unwrap().is_null() {
                            "null".to_string()
                        } else if let Ok(v) = r.try_get::<i64, _>(k) {
                            v.to_string()
                        } else if let Ok(v) = r.try_get::<f64, _>(k) {
                            format!("{:#x}", v.to_bits())
                        } else if let Ok(v) = r.try_get::<String, _>(k) {
                            v
                        } else {
                            r.try_get::<Vec<u8>, _>(k).unwrap().iter().map(|b| format!("{b:02x}")).collect()
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("|")
            })
            .collect();
        c.close().await.unwrap();
        out
    })
}

pub fn integrity_ok(db: &Path) -> bool {
    rt().block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=ro", db.display())).await.unwrap();
        let (r,): (String,) = sqlx::query_as("PRAGMA integrity_check").fetch_one(&mut c).await.unwrap();
        r == "ok"
    })
}

/// The id of the first job of the database, once it exists and has one.
pub fn first_job(db: &Path) -> Option<String> {
    if !db.exists() || sql_ints(db, "SELECT COUNT(*) FROM sqlite_master WHERE name = 'jobs'")[0] == 0 {
        return None;
    }
    let n = sql_ints(db, "SELECT COUNT(*) FROM jobs")[0];
    (n > 0).then(|| status(db)[0]["job"].as_str().unwrap().to_string())
}

/// Checkpoint cycles recorded in the database for `job`, newest first.
pub fn checkpoint_records(db: &Path, job: &str) -> Vec<i64> {
    sql_ints(db, &format!("SELECT cycle FROM checkpoints WHERE job = '{job}' ORDER BY cycle DESC"))
}

pub fn side(db: &Path, rest: &str) -> PathBuf {
    PathBuf::from(format!("{}.d/{rest}", db.display()))
}

/// A tmpfs mounted on a fresh folder; unmounted when dropped.
pub struct Tmpfs {
    pub dir: PathBuf,
}

impl Tmpfs {
    /// `None` (with a message) where mounting is not permitted (not root).
    pub fn mount(parent: &Path, name: &str, size: &str) -> Option<Tmpfs> {
        let dir = parent.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let st = Command::new("mount").args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs", s(&dir)]).status();
        if !st.is_ok_and(|s| s.success()) {
            // `.ci/run` sets this where mounting must work: the test may not skip there.
            assert!(std::env::var_os("DISCO_REQUIRE_MOUNT").is_none(), "cannot mount a tmpfs at {}", dir.display());
            eprintln!("SKIPPED: cannot mount a tmpfs here (this test needs root)");
            return None;
        }
        Some(Tmpfs { dir })
    }

    pub fn remount_read_only(&self) {
        assert!(Command::new("mount").args(["-o", "remount,ro", s(&self.dir)]).status().unwrap().success());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").args(["-l", s(&self.dir)]).status();
    }
}

/// Every file and folder under `dir` (relative), sorted.
pub fn tree(dir: &Path) -> Vec<String> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
            let p = e.path();
            out.push(p.strip_prefix(base).unwrap().display().to_string());
            if p.is_dir() {
                walk(base, &p, out);
            }
        }
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v);
    v.sort();
    v
}
