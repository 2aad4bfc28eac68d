"""Synthetic data for tests."""
