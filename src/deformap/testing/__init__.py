"""Generators of small maps for tests and examples (kept apart from ``tests/``).

Each generator says how it makes its data; all take a seed.
"""
