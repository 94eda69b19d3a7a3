"""The version, in one place: read by the package, the provenance records and the build."""

__version__ = "0.1.0"
