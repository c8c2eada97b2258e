"""Plant simulation, network emulator, reference clock, scenarios, launcher, recorder, reports, CLI."""
