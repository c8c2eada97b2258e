"""In-process closed loop for one or more agents, no network: perfect, one-step-old plans.

Every step each agent solves with the plans its neighbours published at the
previous step (what a synchronous distributed scheme sees with zero delay),
resampled to its own grid with tail recovery [5.22]; then every plant moves
one sampling time under the first input [5.17]. Used by tests, the solver
benchmark and the offline design's Algorithm 1 run. Agents share one
sampling time here; heterogeneous clocks are the distributed runtime's job.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agents.controller import Controller, Source
from agents.models.base import VehicleModel
from agents.neighbours import resample
from agents.ocp.collision_potential import exact_potential
from agents.ocp.problem import StepParams
from bus.codecs.raw import interpolator

# goal(t, plans) -> (goal (Np+1, nz), u_ref (m,) or None); plans: each agent's last z-plan
GoalFn = Callable[[float, list[np.ndarray | None]], tuple[np.ndarray, np.ndarray | None]]


@dataclass
class SimAgent:
    controller: Controller
    plant: VehicleModel  # the "true" model integrating this agent's state
    x0: np.ndarray
    goal: GoalFn
    neighbours: tuple[int, ...] = ()  # agent indices, in the order of the problem's S slots
    align: np.ndarray | None = None  # (M, nz) alignment vectors a^ij
    rho_x: np.ndarray | None = None
    rho_w: np.ndarray | None = None
    disturbance: Callable[[int, np.ndarray], np.ndarray] | None = None  # (step, x) -> w added to x+


@dataclass
class SimResult:
    T: float
    states: np.ndarray  # (steps+1, N, n) for equal n; else object array per agent
    inputs: list[np.ndarray]  # per agent (steps, m)
    plans: list[list[np.ndarray]]  # per agent, per step: the z-plan followed
    sources: list[list[str]]
    solve_ms: list[np.ndarray]
    iterations: list[np.ndarray]
    costs: list[np.ndarray]  # optimal value V^i_t
    phi_exact: list[np.ndarray]  # exact potential [5.26] of the plan followed
    slacks: list[np.ndarray]  # largest slack of the soft state constraints of the plan followed
    counts: list[dict] = field(default_factory=list)

    def trajectory(self, i: int) -> np.ndarray:
        return np.array([s[i] for s in self.states])


def _predicted(z: np.ndarray, t: float, T: float):
    """A published plan as a callable trajectory on its sender's grid."""
    return interpolator(t + T * np.arange(len(z)), z)


_PER_AGENT = ("inputs", "plans", "sources", "solve_ms", "iterations", "costs", "phi_exact", "slacks")
_ARRAYS = ("inputs", "solve_ms", "iterations", "costs", "phi_exact", "slacks")


def _neighbour_plans(a: SimAgent, agents: list[SimAgent], xs: list[np.ndarray],
                     last_plans: list[np.ndarray | None], t: float, T: float) -> np.ndarray:
    """Each neighbour's plan of the previous step on this agent's grid, tail recovered [5.22];
    before a neighbour's first plan, its current output held."""
    pb = a.controller.solver.problem
    own = t + T * np.arange(pb.Np + 1)
    neigh = np.zeros((pb.n_neighbours, pb.Np + 1, pb.model.nz))
    for slot, j in enumerate(a.neighbours):
        if last_plans[j] is None:
            zj = agents[j].plant.outputs(xs[j][None, :], np.zeros((1, agents[j].plant.m)))[0]
            traj = _predicted(zj[None, :], t, T)
        else:
            traj = _predicted(last_plans[j], t - T, T)
        neigh[slot], _ = resample(traj, own)
    return neigh


def _plan_potential(sp: StepParams, pb, outputs: np.ndarray) -> float:
    """The exact collision potential [5.26] of the plan followed, summed over the neighbours."""
    if pb.collision is None:
        return 0.0
    rho = np.zeros(pb.Np + 1) if sp.rho_x is None else np.asarray(sp.rho_x)
    if sp.rho_w is not None:
        rho = rho + np.asarray(sp.rho_w)
    pos = list(pb.model.position)
    return sum(exact_potential(outputs[:, pos], sp.neighbours[s][:, pos], rho, pb.collision)
               for s in range(pb.n_neighbours))


def simulate(agents: list[SimAgent], steps: int,
             observer: Callable[[int, int, StepParams], None] | None = None) -> SimResult:
    """Run ``steps`` sampling periods; ``observer(step, agent, params)`` sees every OCP posed."""
    T = agents[0].plant.T
    if any(abs(a.plant.T - T) > 1e-12 or abs(a.controller.solver.problem.model.T - T) > 1e-12 for a in agents):
        raise ValueError("simulate: every agent and plant must share one sampling time")
    xs = [np.asarray(a.x0, dtype=float) for a in agents]
    history = [list(xs)]
    last_plans: list[np.ndarray | None] = [None] * len(agents)
    res = SimResult(T=T, states=np.empty(0), **{f: [[] for _ in agents] for f in _PER_AGENT})
    for k in range(steps):
        t = k * T
        new_plans = []
        for i, a in enumerate(agents):
            pb = a.controller.solver.problem
            neigh = _neighbour_plans(a, agents, xs, last_plans, t, T) if pb.n_neighbours else None
            goal, u_ref = a.goal(t, last_plans)
            sp = StepParams(x0=xs[i], goal=goal, u_ref=u_ref, neighbours=neigh, align=a.align,
                            rho_x=a.rho_x, rho_w=a.rho_w)
            if observer is not None:
                observer(k, i, sp)
            step = a.controller.step(sp)
            sol = step.solution
            new_plans.append(sol.outputs)
            res.inputs[i].append(step.u)
            res.plans[i].append(sol.outputs)
            res.sources[i].append(str(step.source))
            res.solve_ms[i].append(step.solve_ms)
            res.iterations[i].append(step.iterations)
            res.costs[i].append(sol.cost if step.source is Source.optimal else np.nan)
            res.phi_exact[i].append(_plan_potential(sp, pb, sol.outputs))
            res.slacks[i].append(sol.slack)
        for i, a in enumerate(agents):
            x_next = a.plant.step(xs[i], res.inputs[i][-1])
            if a.disturbance is not None:
                x_next = x_next + a.disturbance(k, xs[i])
            xs[i] = x_next
        last_plans = new_plans
        history.append(list(xs))
    same_n = len({len(x) for x in xs}) == 1
    res.states = np.array(history) if same_n else np.array(history, dtype=object)
    for f in _ARRAYS:
        setattr(res, f, [np.array(v) for v in getattr(res, f)])
    res.counts = [dict(a.controller.counts) for a in agents]
    return res
