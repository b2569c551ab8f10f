-- SQLite reads a whole value to return any part of it, so a trace is kept as numbered pieces of
-- 8192 samples (655 360 bytes: trace::CHUNK_ROWS rows of 80 bytes) that can be served one at a
-- time. A trace of no samples is one empty piece, so that "no trace" stays distinct from it.
CREATE TABLE trace_chunks (
    job_id TEXT NOT NULL,
    idx INTEGER NOT NULL,
    samples BLOB NOT NULL,
    PRIMARY KEY (job_id, idx)
);
INSERT INTO trace_chunks (job_id, idx, samples)
WITH RECURSIVE parts (job_id, idx) AS (
    SELECT job_id, 0 FROM traces
    UNION ALL
    SELECT parts.job_id, parts.idx + 1 FROM parts JOIN traces ON traces.job_id = parts.job_id
    WHERE (parts.idx + 1) * 655360 < length(traces.samples)
)
SELECT parts.job_id, parts.idx, COALESCE(substr(traces.samples, parts.idx * 655360 + 1, 655360), X'')
FROM parts JOIN traces ON traces.job_id = parts.job_id;
DROP TABLE traces;
