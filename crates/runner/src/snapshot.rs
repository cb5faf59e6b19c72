//! Configuration snapshots: the discs and the contact forces of a job at chosen extracts, for
//! force-chain pictures and for analyses the extract columns do not anticipate.
//!
//! What is kept, per snapshot: every disc's centre and radius, the boundary discs in hull
//! order (counter-clockwise), and every touching pair (i < j) with its normal force (positive
//! in compression) and shear force (on disc i along +t, t = (−n_y, n_x), n from i to j). All
//! f64 values are stored exactly, so a snapshot can be re-analysed with the same numbers the
//! extract was computed from.
//!
//! When (`[extract] snapshots`, [`Snapshots`]): at stage ends, every k-th extract, or the
//! first extract at or past given strains. Whether an extract gets a snapshot is decided from
//! the job's spec and the extracts so far only, both of which a checkpoint restores, so a
//! resumed job writes exactly the snapshots an uninterrupted one writes; the rows are keyed by
//! (job, cycle), refer to their extract, and are trimmed with the extracts on a resume.
//!
//! Storage: one row per snapshot in `snapshots` (migration 0005), the data a zlib-compressed
//! blob of byte-shuffled columns (each value's bytes grouped by significance, which lets
//! deflate find the repetition in exponents and high mantissa bytes). Measured cost: see
//! `DESIGN.md` ("Snapshots").

use std::io::{Read, Write};

use disco_dem::apparatus::test::TestRun;
use serde_json::Value;
use sqlx::{Row, SqlitePool};

use crate::results::Extract;
use crate::spec::Snapshots;
use crate::store::StoreError;
use crate::table::{Table, num};

/// Magic and format version at the start of every blob.
const MAGIC: &[u8; 4] = b"DSN1";
/// The `format` column of rows written by this build.
pub const FORMAT: i64 = 1;

/// A job's configuration at one extract.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Snapshot {
    pub cycle: u64,
    /// Stage index (in `JobSpec::stages`) of the extract.
    pub stage: u32,
    /// Disc centres and radii, by disc index.
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub r: Vec<f64>,
    /// Boundary discs, hull order (counter-clockwise).
    pub boundary: Vec<u32>,
    /// Touching pairs (i < j) and their forces.
    pub i: Vec<u32>,
    pub j: Vec<u32>,
    pub f_n: Vec<f64>,
    pub f_t: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    #[error("snapshot data is not in a format this build reads ({0})")]
    Format(String),
    #[error("snapshot data are inconsistent: {0}")]
    Corrupt(String),
}

impl Snapshot {
    /// The state of a running test, at the extract (`cycle`, `stage`) it has just taken.
    pub fn capture(run: &TestRun, cycle: u64, stage: u32) -> Snapshot {
        let kin = &run.world.discs().kin;
        let mut s = Snapshot {
            cycle,
            stage,
            x: kin.iter().map(|k| k.x).collect(),
            y: kin.iter().map(|k| k.y).collect(),
            r: kin.iter().map(|k| k.r).collect(),
            boundary: run.apparatus.boundary.vertices.iter().map(|&v| v as u32).collect(),
            ..Default::default()
        };
        for c in run.world.contacts() {
            s.i.push(c.i as u32);
            s.j.push(c.j as u32);
            s.f_n.push(c.force.fn_);
            s.f_t.push(c.force.ft);
        }
        s
    }

    pub fn discs(&self) -> usize {
        self.x.len()
    }

    pub fn contacts(&self) -> usize {
        self.i.len()
    }

    /// Whether disc k is a boundary disc.
    pub fn boundary_flags(&self) -> Vec<bool> {
        let mut f = vec![false; self.discs()];
        for &b in &self.boundary {
            if let Some(x) = f.get_mut(b as usize) {
                *x = true;
            }
        }
        f
    }

    /// The stored blob: [`MAGIC`], then zlib of the counts and the shuffled columns.
    pub fn encode(&self) -> Vec<u8> {
        let mut raw = Vec::with_capacity(12 + self.discs() * 24 + self.contacts() * 24 + self.boundary.len() * 4);
        for n in [self.discs(), self.boundary.len(), self.contacts()] {
            raw.extend_from_slice(&(n as u32).to_le_bytes());
        }
        for col in [&self.x, &self.y, &self.r] {
            shuffled(&mut raw, col.iter().map(|v| v.to_le_bytes()));
        }
        shuffled(&mut raw, self.boundary.iter().map(|v| v.to_le_bytes()));
        shuffled(&mut raw, self.i.iter().map(|v| v.to_le_bytes()));
        shuffled(&mut raw, self.j.iter().map(|v| v.to_le_bytes()));
        for col in [&self.f_n, &self.f_t] {
            shuffled(&mut raw, col.iter().map(|v| v.to_le_bytes()));
        }
        let mut out = MAGIC.to_vec();
        let mut z = flate2::write::ZlibEncoder::new(&mut out, flate2::Compression::default());
        // Writing into a Vec cannot fail.
        let _ = z.write_all(&raw);
        let _ = z.finish();
        out
    }

    /// Read a blob written by [`Snapshot::encode`]; `cycle` and `stage` come from its row.
    pub fn decode(data: &[u8], cycle: u64, stage: u32) -> Result<Snapshot, SnapshotError> {
        let body = data.strip_prefix(MAGIC.as_slice()).ok_or_else(|| {
            SnapshotError::Format(format!("starts with {:?}", String::from_utf8_lossy(&data[..data.len().min(4)])))
        })?;
        let mut raw = Vec::new();
        flate2::read::ZlibDecoder::new(body)
            .read_to_end(&mut raw)
            .map_err(|e| SnapshotError::Corrupt(format!("decompressing: {e}")))?;
        let mut rd = Reader { raw: &raw, at: 0 };
        let counts: Vec<usize> = (0..3).map(|_| rd.take::<4>(1).map(|v| u32::from_le_bytes(v[0]) as usize)).collect::<Result<_, _>>()?;
        let (n, nb, nc) = (counts[0], counts[1], counts[2]);
        let f64s = |rd: &mut Reader, k| rd.take::<8>(k).map(|v| v.into_iter().map(f64::from_le_bytes).collect::<Vec<_>>());
        let u32s = |rd: &mut Reader, k| rd.take::<4>(k).map(|v| v.into_iter().map(u32::from_le_bytes).collect::<Vec<_>>());
        let s = Snapshot {
            cycle,
            stage,
            x: f64s(&mut rd, n)?,
            y: f64s(&mut rd, n)?,
            r: f64s(&mut rd, n)?,
            boundary: u32s(&mut rd, nb)?,
            i: u32s(&mut rd, nc)?,
            j: u32s(&mut rd, nc)?,
            f_n: f64s(&mut rd, nc)?,
            f_t: f64s(&mut rd, nc)?,
        };
        if rd.at != raw.len() {
            return Err(SnapshotError::Corrupt(format!("{} bytes left over", raw.len() - rd.at)));
        }
        if let Some(k) = s.boundary.iter().chain(&s.i).chain(&s.j).find(|&&k| k as usize >= n) {
            return Err(SnapshotError::Corrupt(format!("disc index {k} out of range (there are {n} discs)")));
        }
        Ok(s)
    }
}

/// Append the values' bytes grouped by position: all first bytes, then all second bytes, …
fn shuffled<const W: usize>(out: &mut Vec<u8>, values: impl Iterator<Item = [u8; W]> + Clone) {
    for b in 0..W {
        out.extend(values.clone().map(|v| v[b]));
    }
}

struct Reader<'a> {
    raw: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    /// `k` values of `W` bytes written by [`shuffled`].
    fn take<const W: usize>(&mut self, k: usize) -> Result<Vec<[u8; W]>, SnapshotError> {
        let len = k.checked_mul(W).filter(|l| self.at + l <= self.raw.len());
        let Some(len) = len else {
            return Err(SnapshotError::Corrupt("data end early".into()));
        };
        let block = &self.raw[self.at..self.at + len];
        self.at += len;
        Ok((0..k).map(|v| std::array::from_fn(|b| block[b * k + v])).collect())
    }
}

impl Snapshot {
    /// The discs as a table: disc, x, y, r, boundary.
    pub fn discs_table(&self) -> Table {
        let flags = self.boundary_flags();
        Table {
            columns: ["disc", "x", "y", "r", "boundary"].iter().map(|s| s.to_string()).collect(),
            rows: (0..self.discs())
                .map(|k| vec![Value::from(k), num(Some(self.x[k])), num(Some(self.y[k])), num(Some(self.r[k])), Value::Bool(flags[k])])
                .collect(),
        }
    }

    /// The touching pairs as a table: i, j, f_n (compression positive), f_t (on i along +t).
    pub fn contacts_table(&self) -> Table {
        Table {
            columns: ["i", "j", "f_n", "f_t"].iter().map(|s| s.to_string()).collect(),
            rows: (0..self.contacts())
                .map(|c| vec![Value::from(self.i[c]), Value::from(self.j[c]), num(Some(self.f_n[c])), num(Some(self.f_t[c]))])
                .collect(),
        }
    }
}

/// Whether the newest of `extracts` (the job's extracts so far, oldest first) gets a snapshot
/// by the `every`/strain forms of `rule`.
pub fn due_at_extract(rule: &Snapshots, extracts: &[Extract]) -> bool {
    let Some((last, before)) = extracts.split_last() else { return false };
    match rule {
        Snapshots::None | Snapshots::StageEnd => false,
        Snapshots::Every(k) => (before.len() as u64).is_multiple_of((*k).max(1)),
        Snapshots::EpsT(targets) => {
            // The first extract at or past each target: εt is not monotonic (unloading), so
            // "past" is measured against the largest εt before this extract.
            let Some(e) = last.eps_t else { return false };
            let reached = before.iter().filter_map(|x| x.eps_t).fold(f64::NEG_INFINITY, f64::max);
            targets.iter().any(|&t| reached < t && t <= e)
        }
    }
}

/// Whether a stage that has just ended at `cycle` gets a snapshot of its last extract (every
/// form but `none`; not again when [`due_at_extract`] already took it).
pub fn due_at_stage_end(rule: &Snapshots, extracts: &[Extract], cycle: u64) -> bool {
    !rule.is_none() && extracts.last().is_some_and(|e| e.cycle == cycle) && !due_at_extract(rule, extracts)
}

/// Upsert one snapshot row (the extract at its cycle must exist).
pub(crate) async fn insert(
    conn: &mut sqlx::SqliteConnection,
    job: &str,
    s: &Snapshot,
    data: &[u8],
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT OR REPLACE INTO snapshots (job, cycle, stage, discs, contacts, format, data) VALUES (?,?,?,?,?,?,?)",
    )
    .bind(job)
    .bind(s.cycle as i64)
    .bind(s.stage as i64)
    .bind(s.discs() as i64)
    .bind(s.contacts() as i64)
    .bind(FORMAT)
    .bind(data)
    .execute(conn)
    .await?;
    Ok(())
}

/// The snapshots of a job (resolved id), oldest first: cycle, stage, eps_t (of its extract),
/// discs, contacts, bytes (stored size).
pub async fn list(pool: &SqlitePool, job: &str) -> Result<Table, StoreError> {
    let rows = sqlx::query(
        "SELECT s.cycle, s.stage, x.eps_t, s.discs, s.contacts, length(s.data) AS bytes
         FROM snapshots s LEFT JOIN extracts x ON x.job = s.job AND x.cycle = s.cycle
         WHERE s.job = ? ORDER BY s.cycle",
    )
    .bind(job)
    .fetch_all(pool)
    .await?;
    let int = |r: &sqlx::sqlite::SqliteRow, c: &str| r.try_get::<i64, _>(c).map(Value::from).unwrap_or(Value::Null);
    Ok(Table {
        columns: ["cycle", "stage", "eps_t", "discs", "contacts", "bytes"].iter().map(|s| s.to_string()).collect(),
        rows: rows
            .iter()
            .map(|r| {
                vec![
                    int(r, "cycle"),
                    int(r, "stage"),
                    num(r.try_get::<Option<f64>, _>("eps_t").ok().flatten()),
                    int(r, "discs"),
                    int(r, "contacts"),
                    int(r, "bytes"),
                ]
            })
            .collect(),
    })
}

/// The snapshot of a job (resolved id) at `cycle`.
pub async fn load(pool: &SqlitePool, job: &str, cycle: u64) -> Result<Snapshot, StoreError> {
    let row = sqlx::query("SELECT stage, format, data FROM snapshots WHERE job = ? AND cycle = ?")
        .bind(job)
        .bind(cycle as i64)
        .fetch_optional(pool)
        .await?
        .ok_or_else(|| StoreError::Other(format!("job {job} has no snapshot at cycle {cycle}")))?;
    let format: i64 = row.try_get("format")?;
    if format != FORMAT {
        return Err(StoreError::Other(format!(
            "the snapshot of job {job} at cycle {cycle} has format {format}; this build reads format {FORMAT}"
        )));
    }
    let stage: i64 = row.try_get("stage")?;
    let data: Vec<u8> = row.try_get("data")?;
    Snapshot::decode(&data, cycle, stage as u32)
        .map_err(|e| StoreError::Other(format!("snapshot of job {job} at cycle {cycle}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Snapshot {
        let n = 50;
        let mut s = Snapshot { cycle: 7, stage: 1, ..Default::default() };
        for k in 0..n {
            let t = k as f64 * 0.37;
            s.x.push(10.0 * t.cos() + 1e-9 * k as f64);
            s.y.push(-3.0 * t.sin());
            s.r.push(0.8 + 0.01 * (k % 7) as f64);
        }
        s.boundary = vec![0, 5, 9, 3];
        for k in 0..n as u32 - 1 {
            s.i.push(k);
            s.j.push(k + 1);
            s.f_n.push(if k == 3 { 0.0 } else { 1.0e5 * (1.0 + k as f64).ln() });
            s.f_t.push(-2.5e4 / (1.0 + k as f64));
        }
        s.f_n[4] = f64::MIN_POSITIVE;
        s.f_t[5] = -0.0;
        s
    }

    #[test]
    fn encode_decode_round_trips_every_bit() {
        let s = sample();
        let blob = s.encode();
        let back = Snapshot::decode(&blob, 7, 1).unwrap();
        assert_eq!(back, s);
        assert!(back.f_t[5].is_sign_negative(), "−0 keeps its sign");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.x), bits(&s.x));
        assert_eq!(back.boundary_flags().iter().filter(|b| **b).count(), 4);
    }

    #[test]
    fn damaged_blobs_are_refused_not_misread() {
        let blob = sample().encode();
        assert!(matches!(Snapshot::decode(b"PNG....", 0, 0), Err(SnapshotError::Format(_))));
        assert!(Snapshot::decode(&blob[..blob.len() - 5], 0, 0).is_err());
        // A valid stream whose counts promise more than it holds.
        let mut raw = Vec::new();
        raw.extend_from_slice(&3u32.to_le_bytes());
        raw.extend_from_slice(&0u32.to_le_bytes());
        raw.extend_from_slice(&0u32.to_le_bytes());
        let mut b = MAGIC.to_vec();
        let mut z = flate2::write::ZlibEncoder::new(&mut b, flate2::Compression::default());
        z.write_all(&raw).unwrap();
        z.finish().unwrap();
        let e = Snapshot::decode(&b, 0, 0).unwrap_err();
        assert!(e.to_string().contains("end early"), "{e}");
    }

    fn extracts(eps: &[f64]) -> Vec<Extract> {
        eps.iter().enumerate().map(|(k, &e)| Extract { cycle: 100 * k as u64, eps_t: Some(e), ..Default::default() }).collect()
    }

    #[test]
    fn the_schedule_picks_every_kth_and_the_first_extract_past_each_strain() {
        let xs = extracts(&[0.0, 0.01, 0.02, 0.03, 0.02, 0.035, 0.05]);
        let picked = |rule: &Snapshots| (1..=xs.len()).filter(|&n| due_at_extract(rule, &xs[..n])).map(|n| n - 1).collect::<Vec<_>>();
        assert_eq!(picked(&Snapshots::Every(1)), vec![0, 1, 2, 3, 4, 5, 6]);
        assert_eq!(picked(&Snapshots::Every(3)), vec![0, 3, 6]);
        assert_eq!(picked(&Snapshots::StageEnd), Vec::<usize>::new());
        // 0.02 is first reached at extract 2 (not again at 4, after unloading); 0.034 at 5;
        // 0.04 and 0.045 both at 6; 0.1 never.
        assert_eq!(picked(&Snapshots::EpsT(vec![0.02, 0.034, 0.04, 0.045, 0.1])), vec![2, 5, 6]);
        // Stage ends: the last extract, unless the rule already took it.
        assert!(due_at_stage_end(&Snapshots::StageEnd, &xs, 600));
        assert!(!due_at_stage_end(&Snapshots::StageEnd, &xs, 650), "no extract at the end cycle");
        assert!(!due_at_stage_end(&Snapshots::Every(3), &xs, 600), "taken as the 3rd");
        assert!(due_at_stage_end(&Snapshots::Every(4), &xs, 600));
        assert!(!due_at_stage_end(&Snapshots::None, &xs, 600));
    }
}
