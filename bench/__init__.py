"""Benchmarks that print their figures: ``python -m bench`` runs them all, ``python -m bench.NAME`` one."""
