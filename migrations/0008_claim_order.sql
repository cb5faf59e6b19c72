-- Issue 12: the claim order. Workers claim the longest expected job first (LPT), and not a job
-- whose prepared sample another worker of the same process is still making while another job
-- is runnable (queue::claim). Both facts are known before the job runs (crates/runner/src/plan.rs)
-- and stored when it is inserted.

-- Estimated work of the job (disc-cycles of its loading; only compared between jobs). NULL: not
-- estimated yet (a row of an older build): estimated from `spec` when a newer build opens the
-- database (queue::estimate_missing), so old databases are claimed in the same order.
ALTER TABLE jobs ADD COLUMN cost REAL;
-- The prepared-sample keys (`samples.key`) the job needs, as a JSON array. NULL: none known.
ALTER TABLE jobs ADD COLUMN sample_keys TEXT;
