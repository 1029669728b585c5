"""The package version, in a module of its own: everything that records it (run headers,
results files, reports) imports it from here, below every other layer."""

__version__ = "0.1.0"
