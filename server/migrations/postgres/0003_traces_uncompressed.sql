-- Traces are rows of binary floats, which pglz cannot shrink: store them out of line without
-- trying, so that storing a job's end spends no CPU on a failed compression.
ALTER TABLE traces ALTER COLUMN samples SET STORAGE EXTERNAL;
