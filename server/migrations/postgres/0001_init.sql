-- Jobs, traces and sweeps; the same tables as the embedded store, with PostgreSQL's types.
-- Results and scenarios are kept as the exact JSON text the server wrote (every float reads back
-- bit for bit); cast to jsonb to query them.
CREATE TABLE jobs (
    seq BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id UUID NOT NULL UNIQUE,
    status TEXT NOT NULL,
    name TEXT,
    scenario TEXT NOT NULL,
    sweep_id UUID,
    created_ms BIGINT NOT NULL,
    started_ms BIGINT,
    finished_ms BIGINT,
    attempts BIGINT NOT NULL DEFAULT 0,
    result TEXT,
    error TEXT
);
CREATE INDEX jobs_status_seq ON jobs (status, seq);
CREATE INDEX jobs_sweep ON jobs (sweep_id) WHERE sweep_id IS NOT NULL;

CREATE TABLE traces (
    job_id UUID PRIMARY KEY REFERENCES jobs (id),
    samples BYTEA NOT NULL
);

CREATE TABLE sweeps (
    id UUID PRIMARY KEY,
    name TEXT,
    spec TEXT NOT NULL,
    axes TEXT[] NOT NULL,
    created_ms BIGINT NOT NULL
);

CREATE TABLE sweep_points (
    sweep_id UUID NOT NULL REFERENCES sweeps (id),
    idx BIGINT NOT NULL,
    vals DOUBLE PRECISION[] NOT NULL,
    job_id UUID NOT NULL REFERENCES jobs (id),
    PRIMARY KEY (sweep_id, idx)
);
