"""The Python API of dnmpc: run a scenario from a notebook, get its results as DataFrames.

    import dnmpc
    sc = dnmpc.Scenario.load("scenarios/triangle.toml").with_(**{"network.delay.high": 1.0})
    run = dnmpc.run(sc, seed=1, duration=3.0)
    run.summary["min_separation"], run.states(), run.packets()

A thin facade (ARCHITECTURE.md): every call is the launcher's, the scenario
loader's, the sweep's or the run directory's own code.
"""

from dnmpc.runs import Run, load_run, run, sweep
from dnmpc.scenario import Scenario

__all__ = ["Run", "Scenario", "load_run", "run", "sweep"]
