-- Slurm backend (issue 11). A job sent to Slurm is owned by its task: jobs.lease_owner is
-- 'slurm:<array job>_<task>' with no lease expiry, so no local worker claims it, from sbatch
-- until Slurm reports the task ended. Results come back as result segments (files in the run
-- directory), each ingested exactly once: its path is recorded here in the same transaction
-- that stores its rows.

-- The newest Slurm task of each job, and what Slurm last said about it.
CREATE TABLE slurm_tasks (
    job          TEXT PRIMARY KEY REFERENCES jobs(id) ON DELETE CASCADE,
    run_dir      TEXT NOT NULL,          -- absolute; specs, results, checkpoints, logs live here
    slurm_id     TEXT NOT NULL,          -- '<array job id>_<task index>', what scancel takes
    array_job    INTEGER NOT NULL,
    task         INTEGER NOT NULL,
    submits      INTEGER NOT NULL DEFAULT 1,  -- times this job was handed to sbatch
    active       INTEGER NOT NULL DEFAULT 1,  -- 0 once Slurm reported the task ended
    state        TEXT,                   -- squeue/sacct state: PENDING, RUNNING, COMPLETED, ...
    reason       TEXT,                   -- squeue's reason for a pending task
    node         TEXT,
    elapsed      TEXT,
    requeues     INTEGER NOT NULL DEFAULT 0,
    submitted_at INTEGER NOT NULL,
    seen_at      INTEGER,                -- last time squeue/sacct answered for it
    ended_at     INTEGER                 -- first time it was seen in a final state
);
CREATE INDEX slurm_tasks_active ON slurm_tasks(active);

-- Result segments already ingested (path is absolute; crc of the whole file).
CREATE TABLE result_segments (
    path        TEXT PRIMARY KEY,
    job         TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    attempt     INTEGER NOT NULL,
    seq         INTEGER NOT NULL,
    crc         INTEGER NOT NULL,
    ingested_at INTEGER NOT NULL
) WITHOUT ROWID;
CREATE INDEX result_segments_job ON result_segments(job, attempt, seq);
