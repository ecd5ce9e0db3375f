"""Benchmarks that print their figures with the machine, the versions and the method (``make bench``)."""
