"""resdob.estimation."""
