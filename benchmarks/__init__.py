"""Benchmarks run by `dnmpc bench ...`; latest results in benchmarks/results/."""
