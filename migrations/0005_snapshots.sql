-- Configuration snapshots at chosen extracts (`[extract] snapshots`): the discs (centres,
-- radii, the boundary discs in hull order) and every touching pair with its normal and shear
-- force, as a zlib-compressed blob of byte-shuffled columns (crates/runner/src/snapshot.rs,
-- `format` 1). Keyed like the extract they belong to, and deleted with it, so a resumed job
-- trims and rewrites its snapshots exactly as it does its extracts.
CREATE TABLE snapshots (
    job      TEXT NOT NULL,
    cycle    INTEGER NOT NULL,
    stage    INTEGER NOT NULL,
    discs    INTEGER NOT NULL,
    contacts INTEGER NOT NULL,
    format   INTEGER NOT NULL,
    data     BLOB NOT NULL,
    PRIMARY KEY (job, cycle),
    FOREIGN KEY (job, cycle) REFERENCES extracts(job, cycle) ON DELETE CASCADE
) WITHOUT ROWID;
