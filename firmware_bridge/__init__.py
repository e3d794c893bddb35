"""resdob.firmware_bridge."""
