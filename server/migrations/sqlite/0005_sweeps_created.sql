-- The pages list the newest sweeps first.
CREATE INDEX IF NOT EXISTS sweeps_created ON sweeps (created_ms);
