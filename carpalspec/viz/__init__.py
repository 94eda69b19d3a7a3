"""carpalspec.viz."""
