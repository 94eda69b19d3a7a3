"""carpalspec.study.analysis."""
