-- Issue 10: lease fencing, progress by phase, checkpoints checked against the rows they need.

-- Claim counter. Every claim of a job increments it and every write of that attempt (extract,
-- stage, checkpoint, heartbeat, outcome) carries it; a write whose epoch is not the job's
-- current one (the job was taken over, or cancelled) is refused, so an owner stalled past its
-- lease can never write over its successor.
ALTER TABLE jobs ADD COLUMN epoch INTEGER NOT NULL DEFAULT 0;
-- Heartbeat counter. Another process takes a running job over only after it has seen `beat`
-- unchanged for a whole lease on its own monotonic clock (wall clocks of two processes are
-- never compared), or once the owner's lock file shows the owner is gone.
ALTER TABLE jobs ADD COLUMN beat INTEGER NOT NULL DEFAULT 0;
-- What a running job is doing (starting, preparing, loading, stopping) and where in it; `cycle`
-- and `cycles_total` count within that phase.
ALTER TABLE jobs ADD COLUMN phase TEXT;
ALTER TABLE jobs ADD COLUMN stage TEXT;
-- Cycle of the checkpoint the current attempt resumed from (NULL: from the start). A checkpoint
-- recorded past it is progress, and the next claim after progress counts as the first attempt
-- again: attempts count the starts since the job last advanced, so kills of a job that keeps
-- advancing never fail it.
ALTER TABLE jobs ADD COLUMN resume_cycle INTEGER;
-- How many extract rows at or below the checkpoint's cycle existed when it was recorded. A
-- resume uses a checkpoint only if they are all still there (else an older one, or the start).
ALTER TABLE checkpoints ADD COLUMN extracts INTEGER;
