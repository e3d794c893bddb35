"""resdob.safety."""
