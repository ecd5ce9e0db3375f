"""Benchmarks that print their figures with the machine, the versions and the method.

``python -m bench`` (``make bench``) runs them all, ``python -m bench.NAME`` one. Each module has
``main(argv: list[str] | None = None) -> int``.
"""
