"""resdob.dynamics."""
