-- A trace's rows have ten f64 columns (80 bytes), or twelve (96 bytes) on the electromechanical
-- plant, whose motor voltage and current follow.
ALTER TABLE traces ADD COLUMN row_bytes INTEGER NOT NULL DEFAULT 80;
