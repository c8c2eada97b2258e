"""Offline robust design of the method: Algorithms 2-6 and 8, small-gain certificates."""
