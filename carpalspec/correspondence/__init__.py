"""carpalspec.correspondence.dense."""
