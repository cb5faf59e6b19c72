-- disco results database, schema version 1.
-- Never edit this file once applied: add 0002_*.sql instead (sqlx refuses changed migrations).
-- Times are unix milliseconds (INTEGER). Stresses are tension-positive, angles in radians.

-- A campaign file as submitted; the same job may belong to several campaigns.
CREATE TABLE campaigns (
    name         TEXT PRIMARY KEY,
    description  TEXT,
    path         TEXT,
    source       TEXT NOT NULL,          -- the campaign file's text at the last submit
    submitted_at INTEGER NOT NULL
);

-- One row per job (identity = hash of resolved parameters, see identity.rs).
CREATE TABLE jobs (
    id            TEXT PRIMARY KEY,
    seq           INTEGER NOT NULL,      -- submission order, used for claim order
    test          TEXT,
    load_path     TEXT NOT NULL,
    mu            REAL NOT NULL,
    kn_r          REAL NOT NULL,
    spec          TEXT NOT NULL,         -- JobSpec as JSON: a daemon needs nothing else
    status        TEXT NOT NULL DEFAULT 'queued'
                  CHECK (status IN ('queued','running','interrupted','done','failed','cancelled')),
    cycle         INTEGER NOT NULL DEFAULT 0,
    cycles_total  INTEGER,
    attempts      INTEGER NOT NULL DEFAULT 0,   -- starts not ended by a graceful interrupt
    max_attempts  INTEGER NOT NULL DEFAULT 3,
    error         TEXT,
    lease_owner   TEXT,                  -- host:pid:nonce of the process running it
    lease_expires INTEGER,               -- a running job past this is taken up again
    heartbeat     INTEGER,
    created_at    INTEGER NOT NULL,
    started_at    INTEGER,
    finished_at   INTEGER,
    updated_at    INTEGER NOT NULL
);
CREATE INDEX jobs_status ON jobs(status, seq);
CREATE INDEX jobs_test ON jobs(test);

CREATE TABLE campaign_jobs (
    campaign TEXT NOT NULL REFERENCES campaigns(name) ON DELETE CASCADE,
    job      TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    position INTEGER NOT NULL,
    PRIMARY KEY (campaign, job)
);
CREATE INDEX campaign_jobs_job ON campaign_jobs(job);

CREATE TABLE stages (
    job         TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    stage       INTEGER NOT NULL,
    name        TEXT NOT NULL,
    start_cycle INTEGER NOT NULL,
    end_cycle   INTEGER,
    end_reason  TEXT,
    PRIMARY KEY (job, stage)
) WITHOUT ROWID;

-- One row per data extract; (job, cycle) is the key so a resumed job upserts, never duplicates.
CREATE TABLE extracts (
    job   TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    cycle INTEGER NOT NULL,
    stage INTEGER NOT NULL,
    eps_n REAL,
    eps_t REAL,
    eps_w REAL,
    sigma_11 REAL,
    sigma_22 REAL,
    sigma_12 REAL,
    sigma_n REAL,
    sigma_t REAL,
    theta_sigma REAL,
    gamma REAL,
    m_v REAL,
    void_ratio REAL,
    l0 REAL,
    f_n0 REAL,
    a REAL,
    theta_a REAL,
    b REAL,
    theta_b REAL,
    a_n REAL,
    theta_f REAL,
    a_t REAL,
    theta_t REAL,
    a_w REAL,
    sigma_n_pred REAL,
    sigma_t_pred REAL,
    a_sigma_pred REAL,
    sigma_n_hist REAL,
    sigma_t_hist REAL,
    err_sigma_n_pct REAL,
    err_sigma_t_pct REAL,
    err_a_sigma_pct REAL,
    max_unbalanced_ratio REAL,
    quasi_static INTEGER,
    PRIMARY KEY (job, cycle)
) WITHOUT ROWID;

-- Orientation histograms of contacts at an extract.
CREATE TABLE histograms (
    job     TEXT NOT NULL,
    cycle   INTEGER NOT NULL,
    bin     INTEGER NOT NULL,
    theta   REAL NOT NULL,
    count   INTEGER NOT NULL,
    fn_mean REAL,
    ft_mean REAL,
    l_mean  REAL,
    PRIMARY KEY (job, cycle, bin),
    FOREIGN KEY (job, cycle) REFERENCES extracts(job, cycle) ON DELETE CASCADE
) WITHOUT ROWID;

-- Final results; written in the same transaction as status = 'done'.
CREATE TABLE job_summaries (
    job         TEXT PRIMARY KEY REFERENCES jobs(id) ON DELETE CASCADE,
    phi_max_deg REAL,
    phi_inf_deg REAL,
    gamma_inf   REAL,
    e_inf       REAL,
    a_inf       REAL,
    a_n_inf     REAL,
    a_t_inf     REAL,
    eps_t_from  REAL,
    eps_t_to    REAL,
    cycle_from  INTEGER,
    cycle_to    INTEGER
);

-- Prepared samples, shared by every job whose sample key matches.
CREATE TABLE samples (
    key        TEXT PRIMARY KEY,
    spec       TEXT NOT NULL,
    data       BLOB NOT NULL,
    created_at INTEGER NOT NULL
);

-- Checkpoint files written (the files themselves live in <DB>.d/checkpoints/<job>/).
CREATE TABLE checkpoints (
    job        TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    cycle      INTEGER NOT NULL,
    path       TEXT NOT NULL,
    crc        INTEGER NOT NULL,
    bytes      INTEGER NOT NULL,
    created_at INTEGER NOT NULL,
    PRIMARY KEY (job, cycle)
) WITHOUT ROWID;
