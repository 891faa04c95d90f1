"""Tests, mirroring pipeline/."""
