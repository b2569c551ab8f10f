-- Design searches (POST /v1/designs): the search's request and how it ended, and one row per case
-- of each evaluated candidate, naming the job that runs it (or, for a case whose scenario did not
-- compile, why). A design's jobs belong to it: retention does not remove them on their own.
CREATE TABLE designs (
    id TEXT PRIMARY KEY,
    name TEXT,
    spec TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    -- running, succeeded, failed or cancelled
    status TEXT NOT NULL,
    ended_ms INTEGER,
    error TEXT
);
CREATE INDEX designs_running ON designs (created_ms) WHERE status = 'running';
CREATE TABLE design_runs (
    design_id TEXT NOT NULL,
    evaluation INTEGER NOT NULL,
    case_idx INTEGER NOT NULL,
    job_id TEXT UNIQUE,
    error TEXT,
    PRIMARY KEY (design_id, evaluation, case_idx)
);
