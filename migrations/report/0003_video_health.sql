-- The detector's health figures per video: one JSON array of rows, one for the whole video or
-- one per stretch of a long one (usual error and its ratio to the model's reference, threshold,
-- frames flagged, picture above the threshold, bright specks a frame, overlay excluded); NULL
-- when no detector ran.
ALTER TABLE videos ADD COLUMN health TEXT;
