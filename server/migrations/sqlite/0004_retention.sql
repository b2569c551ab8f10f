-- Retention (--retain, DELETE ...?purge=true) finds ended jobs by their end time and a sweep's
-- jobs by their sweep.
CREATE INDEX jobs_ended ON jobs (finished_ms) WHERE sweep_id IS NULL;
CREATE INDEX jobs_sweep ON jobs (sweep_id) WHERE sweep_id IS NOT NULL;
