"""resdob.verification."""
