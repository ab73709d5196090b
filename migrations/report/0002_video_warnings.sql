-- What the review warns of per video (footage unlike the detector's training, nothing
-- flagged), one message a line; NULL when there is nothing to warn of.
ALTER TABLE videos ADD COLUMN warnings TEXT;
