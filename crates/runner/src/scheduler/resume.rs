//! Which checkpoint an attempt resumes from.
//!
//! The database's `checkpoints` records are the source of truth, not the folder: a file counts
//! only if its record exists (the record is committed durably after the file is written and
//! after every extract up to its cycle is committed, see `store.rs`), the file verifies (CRC,
//! job, cycle) and matches the record's CRC, and every extract row at or below its cycle that
//! existed when it was recorded is still in the database. The newest one that passes is used;
//! each one passed over is said in the job log and on stderr. None: the job starts over.
//! Checkpoints the executor could not decode are passed over on the next try of the attempt.

use std::collections::HashSet;

use super::shared::Shared;
use crate::store;

/// The checkpoint chosen: its cycle and payload.
pub(super) struct Resume {
    pub cycle: u64,
    pub payload: Vec<u8>,
}

/// Choose the checkpoint of `job` to resume from, skipping the cycles in `skip`. Returns it and
/// what was passed over, for the job log.
pub(super) async fn choose(sh: &Shared, job: &str, skip: &HashSet<u64>) -> Result<(Option<Resume>, Vec<String>), store::StoreError> {
    let records = store::checkpoint_records(&sh.read, job).await?;
    let mut notes = Vec::new();
    let newest_record = records.first().map(|r| r.0);
    let files: Vec<u64> = sh.ckpts.list(job).into_iter().map(|f| f.0).collect();
    for c in files.iter().filter(|c| newest_record.is_none_or(|n| **c > n)) {
        notes.push(format!(
            "checkpoint at cycle {c} has no record in the database (the process stopped between writing it and \
             recording it, or the database lost its last commits): not used"
        ));
    }
    for (cycle, crc, extracts) in records {
        if skip.contains(&cycle) {
            continue;
        }
        let ck = sh.ckpts.clone();
        let jid = job.to_string();
        let loaded = tokio::task::spawn_blocking(move || ck.load(&jid, cycle))
            .await
            .map_err(|e| store::StoreError::Other(e.to_string()))?;
        let why = match loaded {
            Err(e) => Some(format!("checkpoint at cycle {cycle} is invalid ({e})")),
            Ok((_, file_crc)) if file_crc != crc => {
                Some(format!("checkpoint at cycle {cycle} is not the one recorded (CRC {file_crc:08x}, recorded {crc:08x})"))
            }
            Ok((payload, _)) => {
                let have = store::extracts_upto(&sh.read, job, cycle).await?;
                match extracts {
                    Some(need) if have < need => Some(format!(
                        "checkpoint at cycle {cycle} needs the {need} extract rows up to it, but only {have} are in the \
                         database"
                    )),
                    _ => return Ok((Some(Resume { cycle, payload }), notes)),
                }
            }
        };
        if let Some(why) = why {
            notes.push(format!("{why}: using an older one"));
        }
    }
    if !notes.is_empty() {
        notes.push("no usable checkpoint older than those: the job starts from the beginning".into());
    }
    Ok((None, notes))
}
