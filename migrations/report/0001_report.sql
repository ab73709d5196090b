-- The report database (report/report.sqlite): what one review run found, written as the run
-- goes (one transaction per batch of frames and per object), so that an interrupted run keeps
-- everything committed. Times: `*_s` are seconds of presentation time from the start of the
-- video; `*_utc` are ISO 8601 wall-clock times (UTC), known when the video's start is (its
-- container, --start-time); frame indices are 0-based in presentation order.

CREATE TABLE runs (
    id           INTEGER PRIMARY KEY,
    tool         TEXT NOT NULL,           -- "vip-review 0.1.0"
    started_at   TEXT NOT NULL,
    finished_at  TEXT,
    status       TEXT NOT NULL CHECK (status IN ('running', 'finished', 'failed')),
    parameters   TEXT NOT NULL,           -- JSON: inputs, sampling, detector, knowledge, nav
    models       TEXT NOT NULL,           -- JSON: [{role, path, sha256}]
    error        TEXT
);

CREATE TABLE videos (
    id                 INTEGER PRIMARY KEY,
    run_id             INTEGER NOT NULL REFERENCES runs(id),
    path               TEXT NOT NULL,
    bytes              INTEGER,
    content_sha256     TEXT,              -- of the whole file; filled in when hashed
    kind               TEXT,              -- video | stills
    codec              TEXT,
    width              INTEGER,
    height             INTEGER,
    fps                REAL,
    duration_s         REAL,
    frames_expected    INTEGER,
    start_utc          TEXT,              -- wall-clock time of frame 0, if known
    start_utc_source   TEXT,              -- container | --start-time | navigation log
    nav_file           TEXT,
    nav_samples        INTEGER,
    status             TEXT NOT NULL CHECK (status IN ('reviewing', 'done', 'failed')),
    frames_decoded     INTEGER,
    frames_analysed    INTEGER,
    seconds            REAL,              -- wall time reviewing it
    error              TEXT,
    damage             TEXT               -- human-readable summary of damage found, if any
);

CREATE TABLE frames (
    video_id     INTEGER NOT NULL REFERENCES videos(id),
    frame_index  INTEGER NOT NULL,
    time_s       REAL NOT NULL,
    score        REAL,                    -- detector's frame score (NULL without a detector)
    anomalous    INTEGER NOT NULL,
    boxes        INTEGER NOT NULL,        -- detector boxes in the frame
    PRIMARY KEY (video_id, frame_index)
) WITHOUT ROWID;

CREATE TABLE objects (
    id                INTEGER PRIMARY KEY,   -- the object id used in folders and exports
    video_id          INTEGER NOT NULL REFERENCES videos(id),
    track             INTEGER NOT NULL,      -- the tracker's id within the video
    first_frame       INTEGER NOT NULL,
    last_frame        INTEGER NOT NULL,
    start_s           REAL NOT NULL,
    end_s             REAL NOT NULL,
    class             TEXT,                  -- NULL: not judged (no class library)
    is_new            INTEGER,
    probability       REAL,                  -- mean probability of the class (known objects)
    ranked            TEXT,                  -- JSON [[class, probability], …]: the known classes most like it
    confidence        REAL,
    entropy           REAL,
    crops_used        INTEGER,
    decided_by        TEXT,
    best_view_crop    INTEGER,               -- index into crops
    best_view_frame   INTEGER,
    best_view_time_s  REAL,
    latitude          REAL,                  -- navigation at the best view's time
    longitude         REAL,
    depth_m           REAL,
    heading_deg       REAL,
    min_depth_m       REAL,                  -- over the object's detections
    max_depth_m       REAL,
    position_method   TEXT,                  -- interpolated | nearest
    position_note     TEXT,                  -- why there is no position, when there is none
    folder            TEXT NOT NULL,         -- objects/<id>/ relative to the report
    UNIQUE (video_id, track)
);

CREATE TABLE detections (
    id           INTEGER PRIMARY KEY,
    object_id    INTEGER NOT NULL REFERENCES objects(id),
    frame_index  INTEGER NOT NULL,
    time_s       REAL NOT NULL,
    x0 REAL NOT NULL, y0 REAL NOT NULL, x1 REAL NOT NULL, y1 REAL NOT NULL,  -- video pixels, x1/y1 exclusive
    score        REAL NOT NULL
);
CREATE INDEX detections_by_object ON detections(object_id, frame_index);

CREATE TABLE crops (
    object_id    INTEGER NOT NULL REFERENCES objects(id),
    idx          INTEGER NOT NULL,
    frame_index  INTEGER NOT NULL,
    time_s       REAL NOT NULL,
    partial      INTEGER NOT NULL,           -- cut by the picture's edge or an overlay
    file         TEXT NOT NULL,              -- PNG relative to the report
    PRIMARY KEY (object_id, idx)
) WITHOUT ROWID;

-- The navigation used for a video, on its clock (for the report's map).
CREATE TABLE navigation (
    video_id     INTEGER NOT NULL REFERENCES videos(id),
    time_s       REAL NOT NULL,
    latitude     REAL NOT NULL,
    longitude    REAL NOT NULL,
    depth_m      REAL,
    heading_deg  REAL
);
CREATE INDEX navigation_by_video ON navigation(video_id, time_s);

-- The stop rule's trace: one row per crop looked at.
CREATE TABLE steps (
    object_id    INTEGER NOT NULL REFERENCES objects(id),
    step         INTEGER NOT NULL,
    crop         INTEGER NOT NULL,
    class        TEXT NOT NULL,              -- most probable class for that crop
    probability  REAL NOT NULL,
    confidence   REAL NOT NULL,
    entropy      REAL NOT NULL,              -- in units of ln(classes)
    action       TEXT NOT NULL,              -- look | new | known
    PRIMARY KEY (object_id, step)
) WITHOUT ROWID;

-- The class library as it stood at the end of the run.
CREATE TABLE classes (
    run_id       INTEGER NOT NULL REFERENCES runs(id),
    name         TEXT NOT NULL,
    PRIMARY KEY (run_id, name)
);
