"""Experiments over many runs: parameter sweeps and their figures."""
