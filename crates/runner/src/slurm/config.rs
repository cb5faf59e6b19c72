//! The `[slurm]` table of a campaign and the `disco submit --backend slurm` flags that
//! override it: what each array task asks Slurm for, and where the run directory is.
//!
//! ```toml
//! [slurm]
//! partition = "compute"
//! account = "geomech"
//! qos = "normal"
//! cpus_per_task = 2          # also the worker's thread count
//! mem = "2G"                 # --mem (per node = per task here)
//! time = "04:00:00"          # --time; a job that needs longer checkpoints and requeues itself
//! signal_margin = 120        # seconds of warning before the limit (--signal=B:USR1@margin)
//! checkpoint_secs = 300      # checkpoint at least this often as well
//! max_parallel = 20          # at most this many tasks at once (--array=…%20)
//! run_dir = "/scratch/me/runs/sweep"   # shared filesystem; relative = to the campaign file
//! disco = "/home/me/bin/disco"         # the binary the tasks run (default: this one)
//! sbatch = ["--constraint=skylake", "--mail-type=FAIL"]   # extra #SBATCH lines
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

/// `[slurm]` as written (validated when the campaign is parsed).
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SlurmTable {
    pub partition: Option<String>,
    pub account: Option<String>,
    pub qos: Option<String>,
    pub cpus_per_task: Option<Spanned<u32>>,
    pub mem: Option<Spanned<String>>,
    pub time: Option<Spanned<String>>,
    pub signal_margin: Option<Spanned<u32>>,
    pub checkpoint_secs: Option<Spanned<f64>>,
    pub max_parallel: Option<Spanned<u32>>,
    pub run_dir: Option<String>,
    pub disco: Option<String>,
    #[serde(default)]
    pub sbatch: Vec<Spanned<String>>,
}

/// Resolved settings of one submission.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmSettings {
    pub partition: Option<String>,
    pub account: Option<String>,
    pub qos: Option<String>,
    pub cpus_per_task: u32,
    pub mem: Option<String>,
    /// Slurm's time syntax, as given.
    pub time: Option<String>,
    pub signal_margin: u32,
    pub checkpoint_secs: f64,
    pub max_parallel: Option<u32>,
    /// Absolute.
    pub run_dir: PathBuf,
    /// Absolute path of the binary the tasks run.
    pub disco: PathBuf,
    pub sbatch: Vec<String>,
}

pub const DEFAULT_SIGNAL_MARGIN: u32 = 120;
pub const DEFAULT_CHECKPOINT_SECS: f64 = 300.0;

/// Seconds of a Slurm time limit: `M`, `M:S`, `H:M:S`, `D-H`, `D-H:M`, `D-H:M:S`.
pub fn parse_time(s: &str) -> Result<u64, String> {
    let bad = || format!("`{s}` is not a Slurm time (minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS)");
    let num = |x: &str| -> Result<u64, String> {
        if x.is_empty() || !x.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        x.parse::<u64>().map_err(|_| bad())
    };
    let (days, rest) = match s.split_once('-') {
        Some((d, r)) => (Some(num(d)?), r),
        None => (None, s),
    };
    let parts: Vec<&str> = rest.split(':').collect();
    let secs = match (days, parts.as_slice()) {
        (None, [m]) => num(m)? * 60,
        (None, [m, s]) => num(m)? * 60 + num(s)?,
        (None, [h, m, s]) | (Some(_), [h, m, s]) => num(h)? * 3600 + num(m)? * 60 + num(s)?,
        (Some(_), [h]) => num(h)? * 3600,
        (Some(_), [h, m]) => num(h)? * 3600 + num(m)? * 60,
        _ => return Err(bad()),
    };
    let secs = secs + days.unwrap_or(0) * 86_400;
    if secs == 0 {
        return Err(format!("time limit `{s}` is zero"));
    }
    Ok(secs)
}

/// `--mem` syntax: a whole number with an optional K, M, G or T suffix.
pub fn check_mem(s: &str) -> Result<(), String> {
    let digits = s.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) || s.len() - digits.len() > 1 {
        return Err(format!("`{s}` is not a Slurm memory size (e.g. 2000M or 4G)"));
    }
    Ok(())
}

/// A line for `#SBATCH`: one option, no newline (it would end the directive block).
pub fn check_sbatch_line(s: &str) -> Result<(), String> {
    if !s.starts_with('-') || s.contains('\n') || s.contains('\r') {
        return Err(format!("`{s}` is not an sbatch option (one `--option[=value]` per entry)"));
    }
    Ok(())
}

/// Check the table's values; errors carry the span of the offending value.
pub fn validate(t: &SlurmTable) -> Result<(), (Option<std::ops::Range<usize>>, String)> {
    if let Some(c) = &t.cpus_per_task
        && *c.get_ref() == 0
    {
        return Err((Some(c.span()), "cpus_per_task must be at least 1".into()));
    }
    if let Some(m) = &t.mem {
        check_mem(m.get_ref()).map_err(|e| (Some(m.span()), e))?;
    }
    if let Some(x) = &t.time {
        let secs = parse_time(x.get_ref()).map_err(|e| (Some(x.span()), e))?;
        let margin = t.signal_margin.as_ref().map(|m| *m.get_ref()).unwrap_or(DEFAULT_SIGNAL_MARGIN) as u64;
        if margin >= secs {
            let span = t.signal_margin.as_ref().map(|m| m.span()).unwrap_or(x.span());
            return Err((
                Some(span),
                format!("signal_margin ({margin} s) must be shorter than the time limit ({secs} s): the warning would come before the task starts"),
            ));
        }
    }
    if let Some(c) = &t.checkpoint_secs
        && !(c.get_ref().is_finite() && *c.get_ref() > 0.0)
    {
        // inf would mean no periodic checkpoint at all: a task killed without a signal loses
        // everything since it started.
        return Err((Some(c.span()), format!("checkpoint_secs must be a finite number > 0, found {}", c.get_ref())));
    }
    if let Some(m) = &t.max_parallel
        && *m.get_ref() == 0
    {
        return Err((Some(m.span()), "max_parallel must be at least 1".into()));
    }
    for l in &t.sbatch {
        check_sbatch_line(l.get_ref()).map_err(|e| (Some(l.span()), e))?;
    }
    Ok(())
}

impl SlurmSettings {
    /// Legal but unwise settings, for the user to read at submit.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if let Some(secs) = self.time.as_deref().and_then(|t| parse_time(t).ok()) {
            let left = secs.saturating_sub(self.signal_margin as u64);
            if left < 60 {
                w.push(format!(
                    "the time limit leaves {left} s before the USR1 warning; Slurm checks limits only every 30 s, so \
                     the warning can come almost at once and each start gains little (leave the tasks minutes)"
                ));
            }
        }
        if self.signal_margin < 60 {
            w.push(format!(
                "a signal margin of {} s: Slurm sends USR1 up to 30 s late, which may not leave the worker time to checkpoint",
                self.signal_margin
            ));
        }
        w
    }
}

/// Command-line overrides (`None`: take the table's value or the default).
#[derive(Debug, Clone, Default)]
pub struct SlurmFlags {
    pub partition: Option<String>,
    pub account: Option<String>,
    pub qos: Option<String>,
    pub cpus_per_task: Option<u32>,
    pub mem: Option<String>,
    pub time: Option<String>,
    pub signal_margin: Option<u32>,
    pub checkpoint_secs: Option<f64>,
    pub max_parallel: Option<u32>,
    pub run_dir: Option<PathBuf>,
    pub disco: Option<PathBuf>,
    pub sbatch: Vec<String>,
}

/// Settings = flags over the table over defaults. Relative paths of the table are relative
/// to the campaign file's directory, those of flags to the current directory; the default run
/// directory is `runs/<campaign>` beside the campaign file.
pub fn resolve(
    table: Option<&SlurmTable>,
    flags: &SlurmFlags,
    campaign_file: &Path,
    campaign: &str,
) -> Result<SlurmSettings, String> {
    let t = table.cloned().unwrap_or_default();
    let cwd = std::env::current_dir().map_err(|e| format!("current directory: {e}"))?;
    let base = campaign_file.parent().filter(|p| !p.as_os_str().is_empty()).map(|p| cwd.join(p)).unwrap_or(cwd.clone());
    let abs = |base: &Path, p: &Path| if p.is_absolute() { p.to_path_buf() } else { base.join(p) };
    let run_dir = match (&flags.run_dir, &t.run_dir) {
        (Some(f), _) => abs(&cwd, f),
        (None, Some(r)) => abs(&base, Path::new(r)),
        (None, None) => base.join("runs").join(campaign),
    };
    let disco = match (&flags.disco, &t.disco) {
        (Some(f), _) => abs(&cwd, f),
        (None, Some(d)) => abs(&base, Path::new(d)),
        (None, None) => std::env::current_exe().map_err(|e| format!("finding the disco binary: {e}"))?,
    };
    let s = SlurmSettings {
        partition: flags.partition.clone().or(t.partition),
        account: flags.account.clone().or(t.account),
        qos: flags.qos.clone().or(t.qos),
        cpus_per_task: flags.cpus_per_task.or(t.cpus_per_task.map(|c| c.into_inner())).unwrap_or(1),
        mem: flags.mem.clone().or(t.mem.map(|m| m.into_inner())),
        time: flags.time.clone().or(t.time.map(|x| x.into_inner())),
        signal_margin: flags.signal_margin.or(t.signal_margin.map(|m| m.into_inner())).unwrap_or(DEFAULT_SIGNAL_MARGIN),
        checkpoint_secs: flags
            .checkpoint_secs
            .or(t.checkpoint_secs.map(|c| c.into_inner()))
            .unwrap_or(DEFAULT_CHECKPOINT_SECS),
        max_parallel: flags.max_parallel.or(t.max_parallel.map(|m| m.into_inner())),
        run_dir,
        disco,
        sbatch: t.sbatch.into_iter().map(|l| l.into_inner()).chain(flags.sbatch.iter().cloned()).collect(),
    };
    // Flags are checked here (the table was checked with its spans at parse time).
    if s.cpus_per_task == 0 {
        return Err("--cpus-per-task must be at least 1".into());
    }
    if let Some(m) = &s.mem {
        check_mem(m)?;
    }
    if let Some(x) = &s.time {
        let secs = parse_time(x)?;
        if s.signal_margin as u64 >= secs {
            return Err(format!(
                "the signal margin ({} s) must be shorter than the time limit {x} ({secs} s)",
                s.signal_margin
            ));
        }
    }
    if s.checkpoint_secs.is_nan() || s.checkpoint_secs <= 0.0 {
        return Err("--checkpoint-secs must be > 0".into());
    }
    for l in &s.sbatch {
        check_sbatch_line(l)?;
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_time_forms() {
        assert_eq!(parse_time("90").unwrap(), 5400);
        assert_eq!(parse_time("1:30").unwrap(), 90);
        assert_eq!(parse_time("02:00:00").unwrap(), 7200);
        assert_eq!(parse_time("1-12").unwrap(), 86_400 + 12 * 3600);
        assert_eq!(parse_time("1-00:30").unwrap(), 86_400 + 1800);
        assert_eq!(parse_time("2-01:00:05").unwrap(), 2 * 86_400 + 3605);
        for bad in ["", "1h", "1:2:3:4", "-1", "a-1", "0"] {
            assert!(parse_time(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn mem_and_lines() {
        assert!(check_mem("2G").is_ok() && check_mem("1500").is_ok() && check_mem("512M").is_ok());
        assert!(check_mem("2GB").is_err() && check_mem("G").is_err() && check_mem("1.5G").is_err());
        assert!(check_sbatch_line("--constraint=a").is_ok());
        assert!(check_sbatch_line("constraint=a").is_err() && check_sbatch_line("--a\n#SBATCH --b").is_err());
    }

    #[test]
    fn flags_override_table_and_paths_anchor() {
        let t: SlurmTable = toml::from_str("partition = 'p'\ntime = '10'\nrun_dir = 'r'\nsbatch = ['--x=1']").unwrap();
        let f = SlurmFlags { partition: Some("q".into()), sbatch: vec!["--y".into()], ..Default::default() };
        let s = resolve(Some(&t), &f, Path::new("/c/camp.toml"), "camp").unwrap();
        assert_eq!(s.partition.as_deref(), Some("q"));
        assert_eq!(s.time.as_deref(), Some("10"));
        assert_eq!(s.run_dir, PathBuf::from("/c/r"));
        assert_eq!(s.sbatch, vec!["--x=1".to_string(), "--y".to_string()]);
        let s = resolve(None, &SlurmFlags::default(), Path::new("/c/camp.toml"), "camp").unwrap();
        assert_eq!(s.run_dir, PathBuf::from("/c/runs/camp"));
        assert_eq!((s.signal_margin, s.cpus_per_task), (DEFAULT_SIGNAL_MARGIN, 1));
        let f = SlurmFlags { time: Some("1".into()), ..Default::default() };
        assert!(resolve(None, &f, Path::new("/c/camp.toml"), "camp").unwrap_err().contains("margin"));
    }
}
