-- A trace's rows have ten f64 columns (80 bytes), or twelve (96 bytes) on the electromechanical
-- plant, whose motor voltage and current follow. Each piece records the width of its rows.
ALTER TABLE trace_chunks ADD COLUMN row_bytes INTEGER NOT NULL DEFAULT 80;
