"""carpalspec.spectral."""
