-- How big each crop's object looked: its box's sqrt(width * height) and longer side, as
-- fractions of the picture's width (the crop itself is scaled to 64x64). Part of the
-- classifier's features since features version 4; NULL for crops stored before.
ALTER TABLE crops ADD COLUMN box_size REAL;
ALTER TABLE crops ADD COLUMN box_long REAL;
