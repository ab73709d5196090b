-- The class library: what vip-review has learned to recognise, carried from one inspection to
-- the next. A class is made from the crops of the object that was first judged new; a
-- biologist renames and merges classes with `vip-review classes`.
CREATE TABLE classes (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL UNIQUE,
    created_at    TEXT NOT NULL,          -- ISO 8601, UTC
    first_video   TEXT,                   -- where its first object was seen
    first_time_s  REAL,
    objects       INTEGER NOT NULL DEFAULT 1  -- objects labelled with it, over all runs
);

CREATE TABLE crops (
    id           INTEGER PRIMARY KEY,
    class_id     INTEGER NOT NULL REFERENCES classes(id) ON DELETE CASCADE,
    object_key   TEXT NOT NULL,           -- video and track the crop came from
    width        INTEGER NOT NULL,
    height       INTEGER NOT NULL,
    rgb          BLOB NOT NULL,           -- width*height*3 bytes, row-major RGB
    features     BLOB NOT NULL,           -- f64 little-endian, see meta.features_version
    video        TEXT,
    frame_index  INTEGER,
    time_s       REAL
);
CREATE INDEX crops_by_class ON crops(class_id);

CREATE TABLE meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
