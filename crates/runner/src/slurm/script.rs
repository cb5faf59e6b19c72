//! The sbatch script of one job array: task i runs `disco worker` for the i-th job.
//!
//! The batch shell is the only process Slurm's `--signal=B:USR1@margin` reaches, so it passes
//! USR1 and TERM on to the worker (which checkpoints). A worker that dies otherwise — SIGKILL,
//! the OOM killer — is started again in the same allocation and resumes from its newest
//! checkpoint; after a signal the shell never restarts it. `--requeue` lets Slurm restart the
//! task after a node failure or preemption; `--open-mode=append` keeps every start's output.

use super::config::SlurmSettings;

/// Restarts of a worker that died without being asked to stop, per task start.
pub const WORKER_RESTARTS: u32 = 3;

/// Quote for bash (single quotes).
pub fn sh_quote(s: &str) -> String {
    if !s.is_empty() && s.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_./=:@%+,".contains(&b)) {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The script for `jobs` (task i ↔ `jobs[i]`), `campaign` naming it for squeue.
pub fn render(s: &SlurmSettings, campaign: &str, jobs: &[String]) -> String {
    let run = s.run_dir.display().to_string();
    let name: String = campaign.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect();
    let mut o = String::new();
    o.push_str("#!/bin/bash\n");
    o.push_str(&format!("#SBATCH --job-name=disco-{name}\n"));
    let throttle = s.max_parallel.map(|m| format!("%{m}")).unwrap_or_default();
    o.push_str(&format!("#SBATCH --array=0-{}{throttle}\n", jobs.len().saturating_sub(1)));
    o.push_str(&format!("#SBATCH --output={}/slurm/%A_%a.out\n", run));
    o.push_str("#SBATCH --open-mode=append\n");
    o.push_str("#SBATCH --requeue\n");
    o.push_str(&format!("#SBATCH --signal=B:USR1@{}\n", s.signal_margin));
    o.push_str(&format!("#SBATCH --cpus-per-task={}\n", s.cpus_per_task));
    o.push_str("#SBATCH --ntasks=1\n");
    for (k, v) in [("partition", &s.partition), ("account", &s.account), ("qos", &s.qos), ("mem", &s.mem), ("time", &s.time)] {
        if let Some(v) = v {
            o.push_str(&format!("#SBATCH --{k}={v}\n"));
        }
    }
    for l in &s.sbatch {
        o.push_str(&format!("#SBATCH {l}\n"));
    }
    o.push_str(&format!(
        "# disco campaign `{campaign}`: {} job{}, one per array task. Results, checkpoints and logs: {run}\n",
        jobs.len(),
        if jobs.len() == 1 { "" } else { "s" }
    ));
    o.push_str("set -u\n");
    o.push_str("JOBS=(\n");
    for j in jobs {
        o.push_str(&format!("  {}\n", sh_quote(j)));
    }
    o.push_str(")\n");
    o.push_str("JOB=${JOBS[$SLURM_ARRAY_TASK_ID]}\n");
    o.push_str(&format!("DISCO={}\n", sh_quote(&s.disco.display().to_string())));
    o.push_str(&format!("RUN={}\n", sh_quote(&run)));
    o.push_str(&format!(
        r#"echo "disco: job $JOB on $(hostname) as task ${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}} (start $((${{SLURM_RESTART_COUNT:-0}} + 1))) at $(date -Is)"
pid= stop=
trap 'stop=1; [ -n "$pid" ] && kill -USR1 "$pid" 2>/dev/null' USR1
trap 'stop=1; [ -n "$pid" ] && kill -TERM "$pid" 2>/dev/null' TERM INT
rc=0
for try in $(seq 0 {restarts}); do
  "$DISCO" worker --run-dir "$RUN" --job "$JOB" --checkpoint-secs {ckpt} \
    --slurm-task "${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}" &
  pid=$!
  # `wait` returns early (status > 128) when a trapped signal arrives: wait until the worker
  # has exited, then once more for its own status if the last wait was the interrupted one.
  while wait "$pid"; rc=$?; kill -0 "$pid" 2>/dev/null; do :; done
  if [ "$rc" -gt 128 ]; then wait "$pid" 2>/dev/null; r=$?; [ "$r" -ne 127 ] && rc=$r; fi
  pid=
  if [ "$rc" -lt 128 ] || [ -n "$stop" ]; then exit "$rc"; fi
  echo "disco: the worker for job $JOB died (exit status $rc); starting it again from its newest checkpoint" >&2
done
exit "$rc"
"#,
        restarts = WORKER_RESTARTS,
        ckpt = s.checkpoint_secs,
    ));
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn settings() -> SlurmSettings {
        SlurmSettings {
            partition: Some("debug".into()),
            account: None,
            qos: None,
            cpus_per_task: 2,
            mem: Some("2G".into()),
            time: Some("00:10:00".into()),
            signal_margin: 60,
            checkpoint_secs: 30.0,
            max_parallel: Some(4),
            run_dir: PathBuf::from("/shared/runs/my campaign"),
            disco: PathBuf::from("/opt/disco/bin/disco"),
            sbatch: vec!["--constraint=fast".into()],
        }
    }

    #[test]
    fn script_asks_for_what_was_set() {
        let s = render(&settings(), "smoke", &["aaa".into(), "bbb".into(), "ccc".into()]);
        for want in [
            "#SBATCH --array=0-2%4\n",
            "#SBATCH --signal=B:USR1@60\n",
            "#SBATCH --requeue\n",
            "#SBATCH --partition=debug\n",
            "#SBATCH --mem=2G\n",
            "#SBATCH --time=00:10:00\n",
            "#SBATCH --cpus-per-task=2\n",
            "#SBATCH --constraint=fast\n",
            "#SBATCH --output=/shared/runs/my campaign/slurm/%A_%a.out\n",
            "RUN='/shared/runs/my campaign'\n",
            "  bbb\n",
        ] {
            assert!(s.contains(want), "missing {want:?} in\n{s}");
        }
        assert!(!s.contains("--account"));
        // Every #SBATCH line comes before the first command (sbatch stops reading at it).
        let first_cmd = s.lines().position(|l| !l.starts_with('#')).unwrap();
        assert!(s.lines().skip(first_cmd).all(|l| !l.starts_with("#SBATCH")));
    }

    #[test]
    fn script_is_valid_bash() {
        let s = render(&settings(), "it's", &["a".into()]);
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("s.sh");
        std::fs::write(&p, s).unwrap();
        let out = std::process::Command::new("bash").arg("-n").arg(&p).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }

    #[test]
    fn quoting() {
        assert_eq!(sh_quote("abc-1"), "abc-1");
        assert_eq!(sh_quote("a b"), "'a b'");
        assert_eq!(sh_quote("it's"), r"'it'\''s'");
    }
}
