-- Retention (--retain, DELETE ...?purge=true) finds ended jobs by their end time; removing a job
-- checks the points that refer to it, by this index rather than a scan.
CREATE INDEX jobs_ended ON jobs (finished_ms) WHERE sweep_id IS NULL;
CREATE INDEX sweep_points_job ON sweep_points (job_id);
