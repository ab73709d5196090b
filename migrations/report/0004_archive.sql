-- Archive use (issue 27): a report folder keeps the results of every run, each video's keyed by
-- what produced it, so that a run over an archive skips what is already done with the same
-- settings. `content_sha256` is the file's SHA-256 (for a set of stills: the SHA-256 of its
-- images' names and hashes, in order).
ALTER TABLE videos ADD COLUMN settings_key TEXT;          -- SHA-256 of the settings that change results
ALTER TABLE videos ADD COLUMN attempts INTEGER NOT NULL DEFAULT 1;  -- reviews of this content under these settings
ALTER TABLE videos ADD COLUMN earlier_errors TEXT;        -- why the earlier attempts failed, one a line
CREATE INDEX videos_by_content ON videos(content_sha256);

-- The content keys of files already hashed, with what they were computed from: a file whose
-- device, inode, size and modification time are unchanged is not read again.
CREATE TABLE file_keys (
    path      BLOB PRIMARY KEY,   -- the canonical path's bytes
    device    INTEGER NOT NULL,
    inode     INTEGER NOT NULL,
    bytes     INTEGER NOT NULL,
    mtime_ns  INTEGER NOT NULL,
    sha256    TEXT NOT NULL
);
