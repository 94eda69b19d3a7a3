"""carpalspec.volumes.read."""
