-- Design searches (POST /v1/designs): the search's request and how it ended, and one row per case
-- of each evaluated candidate, naming the job that runs it (or, for a case whose scenario did not
-- compile, why). A design's jobs belong to it: retention does not remove them on their own.
CREATE TABLE designs (
    id UUID PRIMARY KEY,
    name TEXT,
    spec TEXT NOT NULL,
    created_ms BIGINT NOT NULL,
    -- running, succeeded, failed or cancelled
    status TEXT NOT NULL,
    ended_ms BIGINT,
    error TEXT
);
CREATE INDEX designs_running ON designs (created_ms) WHERE status = 'running';
CREATE TABLE design_runs (
    design_id UUID NOT NULL REFERENCES designs (id),
    evaluation BIGINT NOT NULL,
    case_idx BIGINT NOT NULL,
    job_id UUID UNIQUE REFERENCES jobs (id),
    error TEXT,
    PRIMARY KEY (design_id, evaluation, case_idx)
);
