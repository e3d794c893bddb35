"""resdob.hil."""
