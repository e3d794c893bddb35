"""resdob.sim."""
