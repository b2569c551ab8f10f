-- The schema of the embedded store as it was before migrations: IF NOT EXISTS, so that a database
-- made by an earlier version is taken over as it is.
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    status TEXT NOT NULL,
    name TEXT,
    scenario TEXT NOT NULL,
    sweep_id TEXT,
    created_ms INTEGER NOT NULL,
    started_ms INTEGER,
    finished_ms INTEGER,
    attempts INTEGER NOT NULL DEFAULT 0,
    result TEXT,
    error TEXT
);
CREATE INDEX IF NOT EXISTS jobs_status_seq ON jobs (status, seq);
CREATE TABLE IF NOT EXISTS traces (
    job_id TEXT PRIMARY KEY,
    samples BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS sweeps (
    id TEXT PRIMARY KEY,
    name TEXT,
    spec TEXT NOT NULL,
    axes TEXT NOT NULL,
    created_ms INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS sweep_points (
    sweep_id TEXT NOT NULL,
    idx INTEGER NOT NULL,
    vals TEXT NOT NULL,
    job_id TEXT NOT NULL,
    PRIMARY KEY (sweep_id, idx)
);
