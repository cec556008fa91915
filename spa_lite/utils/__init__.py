"""Small shared helpers: atomic file writes, environment capture, seeding, validation."""
