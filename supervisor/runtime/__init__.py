"""The run as it happens: run loop, plants, network emulator, faults, liveliness, recorder."""
