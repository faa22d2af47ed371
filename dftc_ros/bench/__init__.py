"""Benchmarks users run with ``dftc bench NAME`` (one module per benchmark)."""
