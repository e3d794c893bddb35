"""resdob.learning."""
