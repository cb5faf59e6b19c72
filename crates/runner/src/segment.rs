//! Result segments: how a worker that may not open the database (a Slurm task on a compute
//! node) hands its results to the one process that writes it.
//!
//! A worker attempt `n` writes `results/<n>-<s>.seg` for s = 1, 2, …: segment 1 at the start
//! (it names the checkpoint the attempt resumed from), one before every checkpoint (the
//! extracts, histograms and stage events since the last one: the same order rule as the local
//! sink, so a checkpoint at cycle C implies every extract and snapshot ≤ C is in a segment) and a last one
//! with the outcome. Each file is written whole ([`crate::atomic_file`]) and checksummed, so a
//! file under a final name is complete or detectably damaged; a torn `.tmp` is never read.
//!
//! Ingestion (`ingest.rs`) applies segments in (attempt, seq) order, one transaction each, and
//! records the segment's path in that same transaction: a segment is ingested exactly once,
//! whoever (a waiting `disco run`, `disco status`) gets there first. Segment 1 of an attempt
//! first deletes rows after its resume cycle, as the local runner does before resuming, so a
//! lost attempt's rows past its last checkpoint never survive beside the new attempt's.
//!
//! Fencing: a segment carries the epoch of the claim its task was submitted with; one of
//! another epoch (a task Slurm reported ended but whose process wrote on, a job since claimed
//! by a local worker or submitted again) is recorded as seen and its rows are refused.
//!
//! Payload: postcard of [`Segment`]; framing: [`crate::atomic_file::frame`] with magic
//! `DISCOSEG`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::atomic_file;
use crate::results::{Extract, Histogram, JobSummary, StageEvent};

const MAGIC: &[u8; 8] = b"DISCOSEG";
/// 2: segments carry the claim's epoch (issue 10).
const VERSION: u32 = 2;

/// Why an attempt stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StopReason {
    /// SIGTERM/SIGINT (scancel, preemption, a node being drained).
    Signal,
    /// Slurm's warning before the time limit (USR1): checkpointed and requeued itself.
    TimeLimit,
}

/// How an attempt ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum End {
    Done { summary: Box<JobSummary>, cycle: u64 },
    Interrupted { cycle: u64, reason: StopReason, requeued: bool },
    /// Final: the job is `failed` with this text.
    Failed { error: String },
}

/// One result row or event, in the order the executor produced it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Record {
    Extract(Box<Extract>, Vec<Histogram>),
    /// A configuration snapshot at the cycle of an extract before it (`Snapshot::encode`).
    Snapshot { cycle: u64, stage: u32, data: Vec<u8> },
    Stage(StageEvent),
    /// A checkpoint file was written (after every row ≤ `cycle` was in earlier segments).
    Checkpoint { cycle: u64, path: String, crc: u32, bytes: u64 },
    /// A prepared sample was made and stored at `RunDir::sample(key)`.
    Sample { key: String },
    /// Latest progress when the segment was written.
    Progress { cycle: u64, cycles_total: u64 },
    End(End),
}

/// One segment file's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub job: String,
    /// The epoch of the submission's claim ([`crate::rundir::Claim`]): the fence ingestion
    /// checks, as every local write checks its lease's epoch.
    pub epoch: i64,
    pub attempt: u32,
    pub seq: u32,
    /// Segment 1 only: the cycle of the checkpoint the attempt resumed from (`None`: from the
    /// start). Rows after it belong to a lost attempt.
    pub resume_cycle: Option<u64>,
    /// Who ran it (host, pid, Slurm task), for the log.
    pub worker: String,
    pub records: Vec<Record>,
}

/// Format 1: [`Segment`] without the epoch.
#[derive(Deserialize)]
struct SegmentV1 {
    job: String,
    attempt: u32,
    seq: u32,
    resume_cycle: Option<u64>,
    worker: String,
    records: Vec<Record>,
}

impl Segment {
    pub fn end(&self) -> Option<&End> {
        self.records.iter().rev().find_map(|r| if let Record::End(e) = r { Some(e) } else { None })
    }

    pub fn file_name(attempt: u32, seq: u32) -> String {
        format!("{attempt:04}-{seq:06}.seg")
    }

    pub fn encode(&self) -> Result<Vec<u8>, String> {
        let payload = postcard::to_stdvec(self).map_err(|e| e.to_string())?;
        Ok(atomic_file::frame(MAGIC, VERSION, &payload))
    }

    /// Decode and verify; returns the segment and the file's CRC. A format-1 segment (written
    /// by a build before the epoch fence, for a job claimed before it) reads as epoch 0, the
    /// epoch the schema upgrade gives such jobs: results in flight across the upgrade are kept.
    pub fn decode(b: &[u8]) -> Result<(Segment, u32), String> {
        if let Ok((payload, crc)) = atomic_file::unframe(MAGIC, 1, b) {
            let v1: SegmentV1 = postcard::from_bytes(payload).map_err(|e| format!("undecodable: {e}"))?;
            let SegmentV1 { job, attempt, seq, resume_cycle, worker, records } = v1;
            return Ok((Segment { job, epoch: 0, attempt, seq, resume_cycle, worker, records }, crc));
        }
        let (payload, crc) = atomic_file::unframe(MAGIC, VERSION, b)?;
        let s: Segment = postcard::from_bytes(payload).map_err(|e| format!("undecodable: {e}"))?;
        Ok((s, crc))
    }

    /// Write into `dir` under its final name, atomically.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, String> {
        let path = dir.join(Self::file_name(self.attempt, self.seq));
        let img = self.encode()?;
        atomic_file::write_atomic(&path, &img).map_err(|e| format!("writing {}: {e}", path.display()))?;
        Ok(path)
    }
}

/// Segment files of a job's results directory in (attempt, seq) order; `.tmp` files and
/// anything else are skipped.
pub fn list(dir: &Path) -> Vec<(u32, u32, PathBuf)> {
    let mut v: Vec<(u32, u32, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            let stem = p.file_name()?.to_str()?.strip_suffix(".seg")?.to_string();
            let (a, s) = stem.split_once('-')?;
            Some((a.parse().ok()?, s.parse().ok()?, p))
        })
        .collect();
    v.sort_by_key(|x| (x.0, x.1));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(attempt: u32, seq: u32) -> Segment {
        let e = Extract { cycle: 1000, stage: 0, eps_t: Some(0.1 + 0.2), sigma_n: Some(-2.0e6), quasi_static: Some(true), ..Default::default() };
        let h = vec![Histogram { bin: 0, theta: 0.087, count: 12, fn_mean: Some(1.5e4), ft_mean: None, l_mean: Some(0.98) }];
        Segment {
            job: "abc".into(),
            epoch: 3,
            attempt,
            seq,
            resume_cycle: Some(0),
            worker: "host:1".into(),
            records: vec![
                Record::Extract(Box::new(e), h),
                Record::Stage(StageEvent { index: 0, name: "shear".into(), start_cycle: 0, end_cycle: None, end_reason: None }),
                Record::End(End::Interrupted { cycle: 1000, reason: StopReason::TimeLimit, requeued: true }),
            ],
        }
    }

    #[test]
    fn round_trip_bit_exact() {
        let s = seg(1, 1);
        let (back, _) = Segment::decode(&s.encode().unwrap()).unwrap();
        assert_eq!(back, s);
        let Record::Extract(e, _) = &back.records[0] else { panic!() };
        assert_eq!(e.eps_t.unwrap().to_bits(), (0.1f64 + 0.2).to_bits());
        assert!(matches!(back.end(), Some(End::Interrupted { requeued: true, .. })));
    }

    /// A segment written by the build before the fence (format 1: no epoch field) reads as
    /// epoch 0.
    #[test]
    fn a_format_1_segment_reads_as_epoch_0() {
        #[derive(Serialize)]
        struct V1<'a> {
            job: &'a str,
            attempt: u32,
            seq: u32,
            resume_cycle: Option<u64>,
            worker: &'a str,
            records: &'a [Record],
        }
        let s = seg(1, 2);
        let v1 = V1 { job: &s.job, attempt: 1, seq: 2, resume_cycle: s.resume_cycle, worker: &s.worker, records: &s.records };
        let img = atomic_file::frame(MAGIC, 1, &postcard::to_stdvec(&v1).unwrap());
        let (back, _) = Segment::decode(&img).unwrap();
        assert_eq!(back, Segment { epoch: 0, ..s });
    }

    #[test]
    fn listing_orders_and_skips_torn_files() {
        let d = tempfile::tempdir().unwrap();
        for (a, s) in [(2, 1), (1, 2), (1, 10), (1, 1)] {
            seg(a, s).write(d.path()).unwrap();
        }
        std::fs::write(d.path().join("0003-000001.seg.tmp"), b"half").unwrap();
        let order: Vec<_> = list(d.path()).into_iter().map(|x| (x.0, x.1)).collect();
        assert_eq!(order, vec![(1, 1), (1, 2), (1, 10), (2, 1)]);
        // A truncated final file is detected.
        let p = d.path().join(Segment::file_name(1, 2));
        let b = std::fs::read(&p).unwrap();
        assert!(Segment::decode(&b[..b.len() - 3]).is_err());
    }
}
