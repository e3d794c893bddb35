"""resdob.app."""
