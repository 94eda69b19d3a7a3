"""carpalspec.sensitivity."""
