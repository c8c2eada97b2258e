"""The live view of a run: a web page fed from the run's Zenoh keys."""
