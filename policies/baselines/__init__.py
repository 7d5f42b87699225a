"""Baselines behind the same policy interface as the learned policy."""
