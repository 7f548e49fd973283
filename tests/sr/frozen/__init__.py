"""Frozen copies of earlier library code, kept as test references."""
