-- The limits each job and each search was accepted under, as the JSON of `seasim_api::Limits`: a
-- worker compiles a job, and a search plans its runs, under these rather than under the limits of
-- the server's configuration when it runs. Rows stored before this column have none (NULL) and
-- are compiled under the server's limits.
ALTER TABLE jobs ADD COLUMN limits TEXT;
ALTER TABLE margins ADD COLUMN limits TEXT;
ALTER TABLE designs ADD COLUMN limits TEXT;
