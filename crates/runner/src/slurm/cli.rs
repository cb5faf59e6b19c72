//! Slurm's own command-line tools, run with `tokio::process`, and the parsing of what they
//! print: `sbatch --parsable`, `squeue`, `sacct`, `scancel`, `scontrol`. (No maintained Rust
//! binding exists; the CLI is Slurm's stable interface.)

use std::collections::HashMap;
use std::path::Path;

use tokio::process::Command;

#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    #[error("could not run `{0}` ({1}): is Slurm installed and on PATH?")]
    Spawn(String, std::io::Error),
    #[error("`{cmd}` failed ({status}): {stderr}")]
    Failed { cmd: String, status: String, stderr: String },
    #[error("`{0}` printed something unexpected: {1}")]
    Parse(String, String),
}

async fn run(cmd: &str, args: &[&str]) -> Result<String, SlurmError> {
    let line = format!("{cmd} {}", args.join(" "));
    let out = Command::new(cmd).args(args).output().await.map_err(|e| SlurmError::Spawn(line.clone(), e))?;
    if !out.status.success() {
        return Err(SlurmError::Failed {
            cmd: line,
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `sbatch --parsable SCRIPT` → the array's job id.
pub async fn sbatch(script: &Path) -> Result<u64, SlurmError> {
    let p = script.display().to_string();
    let out = run("sbatch", &["--parsable", &p]).await?;
    parse_sbatch(&out).ok_or_else(|| SlurmError::Parse(format!("sbatch --parsable {p}"), out.trim().to_string()))
}

/// `123` or `123;cluster`.
pub fn parse_sbatch(out: &str) -> Option<u64> {
    out.trim().split(';').next()?.trim().parse().ok()
}

/// `scancel ID…`.
pub async fn scancel(ids: &[String]) -> Result<(), SlurmError> {
    let a: Vec<&str> = ids.iter().map(String::as_str).collect();
    run("scancel", &a).await.map(|_| ())
}

/// `MaxArraySize` of the cluster (array indices must be below it), from `scontrol show config`.
pub async fn max_array_size() -> Result<u64, SlurmError> {
    let out = run("scontrol", &["show", "config"]).await?;
    Ok(parse_max_array_size(&out).unwrap_or(1001))
}

pub fn parse_max_array_size(out: &str) -> Option<u64> {
    out.lines().find_map(|l| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == "MaxArraySize").then(|| v.trim().parse().ok()).flatten()
    })
}

/// What Slurm says about one array task.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TaskInfo {
    /// `PENDING`, `RUNNING`, `COMPLETED`, `CANCELLED`, `TIMEOUT`, … (first word only).
    pub state: String,
    pub reason: Option<String>,
    pub node: Option<String>,
    pub elapsed: Option<String>,
    /// Earlier runs of the task that ended `REQUEUED` (sacct only).
    pub requeues: u32,
}

impl TaskInfo {
    /// Nobody can tell what became of the task (final).
    pub fn unknown() -> Self {
        TaskInfo { state: "UNKNOWN".into(), ..Default::default() }
    }

    /// Slurm will not run this task again.
    pub fn is_final(&self) -> bool {
        !matches!(
            self.state.as_str(),
            "PENDING" | "RUNNING" | "REQUEUED" | "REQUEUE_FED" | "REQUEUE_HOLD" | "RESIZING" | "SUSPENDED" | "COMPLETING"
                | "CONFIGURING" | "SIGNALING" | "STAGE_OUT" | "STOPPED" | "RESV_DEL_HOLD" | "SPECIAL_EXIT"
        )
    }
}

fn field(x: &str) -> Option<String> {
    let x = x.trim();
    (!x.is_empty() && x != "(null)" && x != "None" && x != "None assigned").then(|| x.to_string())
}

/// `squeue -h -r -o '%i|%T|%r|%N|%M'` lines, keyed by `<array>_<task>`.
pub fn parse_squeue(out: &str) -> HashMap<String, TaskInfo> {
    out.lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split('|').collect();
            if f.len() < 5 {
                return None;
            }
            Some((
                f[0].trim().to_string(),
                TaskInfo {
                    state: f[1].trim().to_string(),
                    reason: field(f[2]),
                    node: field(f[3]),
                    elapsed: field(f[4]),
                    requeues: 0,
                },
            ))
        })
        .collect()
}

/// `sacct -n -P -X -D --format=JobID,State,NodeList,Elapsed` lines (every run of a task,
/// oldest first): the last one per task is its state, earlier `REQUEUED` ones count.
pub fn parse_sacct(out: &str) -> HashMap<String, TaskInfo> {
    let mut m: HashMap<String, TaskInfo> = HashMap::new();
    for l in out.lines() {
        let f: Vec<&str> = l.split('|').collect();
        if f.len() < 4 || f[0].contains('[') {
            continue; // a pending array's summary line (`12_[0-3]`)
        }
        let state = f[1].split_whitespace().next().unwrap_or("").to_string();
        let e = m.entry(f[0].trim().to_string()).or_default();
        if e.state == "REQUEUED" {
            e.requeues += 1;
        }
        e.state = state;
        e.node = field(f[2]);
        e.elapsed = field(f[3]);
    }
    m
}

/// Slurm's view of array tasks (`<array>_<task>` ids): squeue for live ones, sacct for the
/// rest. A task neither knows is left out of the answer, or reported `UNKNOWN` (final) on a
/// cluster without accounting (squeue forgets a task `MinJobAge` seconds after it ended).
pub async fn task_states(ids: &[String]) -> Result<HashMap<String, TaskInfo>, SlurmError> {
    let mut arrays: Vec<&str> = ids.iter().filter_map(|i| i.split('_').next()).collect();
    arrays.sort();
    arrays.dedup();
    if arrays.is_empty() {
        return Ok(HashMap::new());
    }
    let list = arrays.join(",");
    let q = match run("squeue", &["-h", "-r", "-o", "%i|%T|%r|%N|%M", "-j", &list]).await {
        Ok(out) => out,
        // Every array already gone from squeue.
        Err(SlurmError::Failed { stderr, .. }) if stderr.contains("Invalid job id") => String::new(),
        Err(e) => return Err(e),
    };
    let mut live = parse_squeue(&q);
    // sacct: the state of tasks squeue no longer lists, and every task's earlier requeues.
    // Without accounting (a cluster that has none) a task squeue forgot is UNKNOWN, for good.
    // Otherwise a task neither lists is left out of the answer and asked about again: sacct
    // may fail (slurmdbd busy) or not list, for a few seconds, a task squeue just dropped
    // (seen on a loaded node right after a scancel), and taking such a task for ended would
    // release, and resubmit, a job that a user scancelled. The caller decides when a task
    // unseen for long is over (`backend::follow`).
    let (acct, no_accounting) = match run("sacct", &["-n", "-P", "-X", "-D", "--format=JobID,State,NodeList,Elapsed", "-j", &list]).await {
        Ok(out) => (parse_sacct(&out), false),
        Err(SlurmError::Failed { stderr, .. }) if accounting_disabled(&stderr) => (HashMap::new(), true),
        Err(e) => {
            tracing::warn!("sacct failed ({e}); tasks squeue no longer lists are asked about again later");
            (HashMap::new(), false)
        }
    };
    let mut out = HashMap::new();
    for id in ids {
        let mut info = match (live.remove(id), acct.get(id)) {
            (Some(q), Some(a)) if q.is_final() => a.clone(),
            (Some(q), _) => q,
            (None, Some(a)) => a.clone(),
            (None, None) if no_accounting => TaskInfo::unknown(),
            (None, None) => continue,
        };
        if let Some(a) = acct.get(id) {
            info.requeues = info.requeues.max(a.requeues);
        }
        out.insert(id.clone(), info);
    }
    Ok(out)
}

/// sacct's answer on a cluster without accounting storage.
fn accounting_disabled(stderr: &str) -> bool {
    stderr.contains("accounting storage is disabled")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_slurm_outputs() {
        assert_eq!(parse_sbatch("4242\n"), Some(4242));
        assert_eq!(parse_sbatch("17;localci\n"), Some(17));
        assert_eq!(parse_sbatch("Submitted batch job 3"), None);
        assert_eq!(parse_max_array_size("AuthType = x\nMaxArraySize            = 1001\n"), Some(1001));

        let q = parse_squeue("1_1|PENDING|BeginTime||0:00\n1_0|RUNNING|None|vm|1:02\n");
        assert_eq!(q["1_1"].state, "PENDING");
        assert_eq!(q["1_1"].reason.as_deref(), Some("BeginTime"));
        assert_eq!(q["1_1"].node, None);
        assert_eq!(q["1_0"].node.as_deref(), Some("vm"));
        assert!(!q["1_0"].is_final());

        // As sacct -D prints a task requeued once, a cancelled one and a pending array.
        let a = parse_sacct(
            "1_0|REQUEUED|vm|00:00:13\n1_1|CANCELLED by 0|vm|00:00:05\n1_0|COMPLETED|vm|00:00:20\n2_[0-3]|PENDING|None assigned|00:00:00\n",
        );
        assert_eq!(a["1_0"].state, "COMPLETED");
        assert_eq!(a["1_0"].requeues, 1);
        assert_eq!(a["1_1"].state, "CANCELLED");
        assert!(a["1_1"].is_final() && a["1_0"].is_final());
        assert!(!a.contains_key("2_[0-3]"));
    }

    /// Fake `squeue` (forgot every task) and `sacct` (answers as given) on PATH; nextest runs
    /// each test in its own process, so PATH is this test's alone.
    fn states_with(sacct_exit: i32, sacct_out: &str, sacct_err: &str) -> HashMap<String, TaskInfo> {
        use std::os::unix::fs::PermissionsExt;
        let d = tempfile::tempdir().unwrap();
        let put = |name: &str, body: &str| {
            let p = d.path().join(name);
            std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        };
        put("squeue", "echo 'slurm_load_jobs error: Invalid job id specified' >&2; exit 1");
        put("sacct", &format!("printf '{sacct_out}'; printf '{sacct_err}' >&2; exit {sacct_exit}"));
        let path = format!("{}:{}", d.path().display(), std::env::var("PATH").unwrap_or_default());
        // SAFETY: set before the runtime starts its threads; this process runs only this test.
        unsafe { std::env::set_var("PATH", path) };
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(task_states(&["7_0".to_string(), "7_1".to_string()])).unwrap()
    }

    #[test]
    fn a_task_squeue_forgot_is_unknown_only_without_accounting() {
        // sacct answered: the task it lists has its state; the one it does not list (a lag
        // seen right after a scancel) is not known yet — not taken for ended.
        let m = states_with(0, "7_0|CANCELLED by 0|vm|00:00:05\\n", "");
        assert_eq!(m["7_0"].state, "CANCELLED");
        assert!(!m.contains_key("7_1"), "{m:?}");
        // No accounting on this cluster: nothing will ever say more than UNKNOWN.
        let m = states_with(1, "", "sacct: error: Slurm accounting storage is disabled");
        assert_eq!(m["7_0"].state, "UNKNOWN");
        // sacct failed (slurmdbd busy): nothing is known yet, so nothing looks ended — a
        // scancelled task taken for UNKNOWN would be resubmitted by a waiting `disco run`.
        let m = states_with(1, "", "sacct: error: slurmdbd: Socket timed out");
        assert!(m.is_empty(), "{m:?}");
    }
}
