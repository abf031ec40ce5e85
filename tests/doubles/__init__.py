"""Test doubles shared by the tests (importable as tests.doubles.* from the repository root)."""
