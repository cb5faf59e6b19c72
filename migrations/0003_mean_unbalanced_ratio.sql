-- The mean out-of-balance force of the free discs over the mean contact normal force at every
-- extract (PFC's ratio), beside DISC's largest-over-largest `max_unbalanced_ratio`.
ALTER TABLE extracts ADD COLUMN mean_unbalanced_ratio REAL;
