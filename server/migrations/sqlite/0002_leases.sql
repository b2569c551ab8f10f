-- Leases: a running job is held by one attempt (worker, attempt number = jobs.attempts, expiry)
-- that heartbeats extend; every attempt has a row in job_attempts.
ALTER TABLE jobs ADD COLUMN lease_worker TEXT;
ALTER TABLE jobs ADD COLUMN lease_expires_ms INTEGER;
ALTER TABLE jobs ADD COLUMN cancel_requested INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN progress REAL NOT NULL DEFAULT 0;
CREATE INDEX jobs_running_lease ON jobs (lease_expires_ms) WHERE status = 'running';

CREATE TABLE job_attempts (
    job_id TEXT NOT NULL,
    attempt INTEGER NOT NULL,
    worker_id TEXT NOT NULL,
    started_ms INTEGER NOT NULL,
    ended_ms INTEGER,
    -- running, ended (its end was stored), expired (its lease ran out), released (given back at
    -- shutdown), interrupted (running when the last process stopped)
    outcome TEXT NOT NULL,
    PRIMARY KEY (job_id, attempt)
);

-- A claim is one UPDATE statement; the trigger makes its attempt row part of it.
CREATE TRIGGER job_attempt_started AFTER UPDATE OF attempts ON jobs
WHEN NEW.attempts > OLD.attempts
BEGIN
    INSERT INTO job_attempts (job_id, attempt, worker_id, started_ms, outcome)
    VALUES (NEW.id, NEW.attempts, COALESCE(NEW.lease_worker, ''), COALESCE(NEW.started_ms, 0), 'running');
END;

-- Likewise an attempt's end: the fenced UPDATE of the job closes its attempt row.
CREATE TRIGGER job_attempt_ended AFTER UPDATE OF status ON jobs
WHEN OLD.status = 'running' AND NEW.status NOT IN ('queued', 'running')
BEGIN
    UPDATE job_attempts SET ended_ms = NEW.finished_ms, outcome = 'ended'
    WHERE job_id = NEW.id AND attempt = NEW.attempts;
END;
