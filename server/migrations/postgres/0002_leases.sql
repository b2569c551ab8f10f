-- Leases: a running job is held by one attempt (worker, attempt number = jobs.attempts, expiry on
-- the database's clock) that heartbeats extend; every attempt has a row in job_attempts.
ALTER TABLE jobs
    ADD COLUMN lease_worker TEXT,
    ADD COLUMN lease_expires_ms BIGINT,
    ADD COLUMN cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
    ADD COLUMN progress DOUBLE PRECISION NOT NULL DEFAULT 0;
CREATE INDEX jobs_running_lease ON jobs (lease_expires_ms) WHERE status = 'running';

CREATE TABLE job_attempts (
    job_id UUID NOT NULL REFERENCES jobs (id),
    attempt BIGINT NOT NULL,
    worker_id TEXT NOT NULL,
    started_ms BIGINT NOT NULL,
    ended_ms BIGINT,
    -- running, ended (its end was stored), expired (its lease ran out), released (given back at
    -- shutdown)
    outcome TEXT NOT NULL,
    PRIMARY KEY (job_id, attempt)
);
