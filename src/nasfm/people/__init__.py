"""Real people: import of recorded walkers (SDD, CSV) and the path predictor on real data."""
