-- Robustness-margin searches (POST /v1/margins): the search's request and how it ended, and one
-- row per run of it, in order, each naming the job that runs it. A margin's jobs belong to it:
-- retention removes them with the margin, not on their own.
CREATE TABLE margins (
    id TEXT PRIMARY KEY,
    name TEXT,
    spec TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    -- running, succeeded, failed or cancelled
    status TEXT NOT NULL,
    ended_ms INTEGER,
    error TEXT
);
CREATE INDEX margins_running ON margins (created_ms) WHERE status = 'running';
CREATE TABLE margin_runs (
    margin_id TEXT NOT NULL,
    idx INTEGER NOT NULL,
    scale REAL NOT NULL,
    job_id TEXT NOT NULL UNIQUE,
    PRIMARY KEY (margin_id, idx)
);
