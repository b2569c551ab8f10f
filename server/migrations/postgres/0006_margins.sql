-- Robustness-margin searches (POST /v1/margins): the search's request and how it ended, and one
-- row per run of it, in order, each naming the job that runs it. A margin's jobs belong to it:
-- retention removes them with the margin, not on their own.
CREATE TABLE margins (
    id UUID PRIMARY KEY,
    name TEXT,
    spec TEXT NOT NULL,
    created_ms BIGINT NOT NULL,
    -- running, succeeded, failed or cancelled
    status TEXT NOT NULL,
    ended_ms BIGINT,
    error TEXT
);
CREATE INDEX margins_running ON margins (created_ms) WHERE status = 'running';
CREATE TABLE margin_runs (
    margin_id UUID NOT NULL REFERENCES margins (id),
    idx BIGINT NOT NULL,
    scale DOUBLE PRECISION NOT NULL,
    job_id UUID NOT NULL UNIQUE REFERENCES jobs (id),
    PRIMARY KEY (margin_id, idx)
);
