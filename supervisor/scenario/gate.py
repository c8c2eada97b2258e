"""The scenario gate: every check across fields of a fleet scenario, at load, before any process starts.

The schema (supervisor/scenario/schema.py) checks each field alone: types,
ranges, finite numbers. This pass checks what needs several fields or the
models: vector lengths by each agent's model, horizons, ids named by the
graph, links, partitions and faults, the codec, and size bounds that keep a
typo (Np = 100000) from costing gigabytes. Each failure is one line naming
the field, without echoing long arrays.
"""

from __future__ import annotations

from functools import cache

from bus.codecs import CodecError, codec_from_spec
from bus.packet import MAX_AGENT_ID

# Fine integration step of the true plants; every agent's T must be a multiple of it.
PLANT_STEP_S = 0.01
# The dense SQP's matrices grow with the square of Np (decisions D9): 1000 steps are about 0.2 GB per agent.
MAX_NP = 1000
MAX_AGENTS = 256  # one OS process each
MAX_WAYPOINTS = 10_000


class GateError(ValueError):
    """One failed check: ``field`` and what is wrong with it."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")


@cache
def _model(name: str, T: float, params: tuple):
    from agents.models import build_model

    return build_model(name, T, dict(params))


def _params(d: dict) -> tuple:
    return tuple(sorted(d.items()))


def _model_of(sc, k: int, a):
    """Agent k's controller model, its true plant built too; a failure names the field that chose it."""
    from agents.models.registry import model_names

    d = sc.defaults
    name = a.model or d.model
    if name not in model_names():
        raise GateError(f"agents.{k}.model" if a.model else "defaults.model",
                        f"unknown {name!r} (allowed: {', '.join(model_names())})")
    try:
        model = _model(name, a.T or d.T, _params({**d.params, **a.params}))
    except (ValueError, TypeError) as exc:
        raise GateError(f"agents.{k}.params" if a.params else "defaults.params", str(exc)) from None
    try:
        _model(name, PLANT_STEP_S, _params({**d.params, **a.params, **d.plant, **a.plant}))
    except (ValueError, TypeError) as exc:
        raise GateError(f"agents.{k}.plant" if a.plant else "defaults.plant", str(exc)) from None
    return model


def _length(field: str, v: list, size: int, what: str) -> None:
    if len(v) != size:
        raise GateError(field, f"expected {size} numbers ({what}), got {len(v)}")


def check_fleet(sc) -> None:
    """Raise GateError on the first check ``sc`` (a schema-valid FleetScenario) fails."""
    d = sc.defaults
    if len(sc.agents) > MAX_AGENTS:
        raise GateError("agents", f"{len(sc.agents)} agents; at most {MAX_AGENTS}")
    ids = {a.id for a in sc.agents}
    for k, a in enumerate(sc.agents):
        if a.id > MAX_AGENT_ID:
            raise GateError(f"agents.{k}.id", f"at most {MAX_AGENT_ID}, got {a.id}")
    try:
        codec = codec_from_spec(sc.codec)
    except CodecError as exc:
        raise GateError("codec", str(exc).removeprefix("codec: ")) from None
    for k, a in enumerate(sc.agents):
        Np, Nc, T = a.Np or d.Np, a.Nc or d.Nc, a.T or d.T
        where = f"agents.{k}" if a.Np or a.Nc else "defaults"
        if Np > MAX_NP:
            raise GateError(f"{where}.Np", f"{Np} exceeds {MAX_NP} (the OCP grows with Np squared)")
        if Nc > Np:
            raise GateError(f"{where}.Nc", f"{Nc} exceeds Np = {Np}")
        if codec.name == "cheb" and codec.param + 1 > Np + 1:
            raise GateError("codec", f"{sc.codec} needs at least {codec.param + 1} samples; agent {a.id} "
                                     f"sends Np + 1 = {Np + 1}")
        ratio = T / PLANT_STEP_S
        if abs(ratio - round(ratio)) > 1e-9:
            raise GateError(f"agents.{k}.T" if a.T else "defaults.T",
                            f"{T} is not a multiple of the plant step {PLANT_STEP_S} s")
        model = _model_of(sc, k, a)
        _length(f"agents.{k}.x0", a.x0, model.n, f"the states of {model.name}")
        _length("defaults.Q", d.Q, model.nz, f"the fleet outputs of {model.name}")
        _length("defaults.R", d.R, model.m, f"the inputs of {model.name}")
        if d.measurement_noise:
            _length("defaults.measurement_noise", d.measurement_noise, model.n, f"the states of {model.name}")
    paths = [("reference.waypoints", sc.reference.waypoints)] if sc.reference is not None else []
    paths += [(f"agents.{k}.waypoints", a.waypoints) for k, a in enumerate(sc.agents) if a.waypoints is not None]
    for field, rows in paths:
        if len(rows) > MAX_WAYPOINTS:
            raise GateError(field, f"{len(rows)} rows; at most {MAX_WAYPOINTS}")
        for k, row in enumerate(rows):
            _length(f"{field}.{k}", row, 2, "a position x, y")
    edges = set()
    for kind in ("undirected", "directed"):
        for k, e in enumerate(getattr(sc.graph, kind)):
            field = f"graph.{kind}.{k}"
            if len(e) != 2:
                raise GateError(field, f"an edge is [from, to], got {len(e)} ids")
            if not set(e) <= ids:
                raise GateError(field, f"{e} names an unknown agent (ids {sorted(ids)})")
            if e[0] == e[1]:
                raise GateError(field, f"self loop at agent {e[0]}")
            edges |= {tuple(e), tuple(e[::-1])} if kind == "undirected" else {tuple(e)}
    _check_network(sc.network, ids, edges)
    for k, f in enumerate(sc.faults):
        if f.t > sc.duration:
            raise GateError(f"faults.{k}.t", f"{f.t} is after the run's end (duration {sc.duration})")


def _check_delay(field: str, delay) -> None:
    """uniform: [low, high]; pareto: scale low, shape high > 0 (normal: mean, std; constant: low)."""
    if delay is not None and delay.dist == "uniform" and delay.high < delay.low:
        raise GateError(f"{field}.high", f"{delay.high} is below low = {delay.low}")
    if delay is not None and delay.dist == "pareto" and not delay.high > 0:
        raise GateError(f"{field}.high", f"the pareto shape must be positive, got {delay.high}")


def _check_network(net, ids: set[int], edges: set[tuple[int, int]]) -> None:
    _check_delay("network.delay", net.delay)
    for k, ln in enumerate(net.links):
        where = f"network.links.{k}"
        if ln.agent is not None:  # a real link of the cluster (`dnmpc cluster up`): cut, bandwidth_kbit
            if ln.agent not in ids:
                raise GateError(f"{where}.agent", f"unknown agent {ln.agent} (ids {sorted(ids)})")
            continue
        if (ln.src, ln.dst) not in edges:
            raise GateError(where, f"{ln.src} -> {ln.dst} is not an edge of the graph")
        _check_delay(f"{where}.delay", ln.delay)
        for m, iv in enumerate(ln.down):
            if len(iv) != 2 or not iv[0] < iv[1]:
                raise GateError(f"{where}.down.{m}", "expected [start, end] with start < end")
    for k, part in enumerate(net.partitions):
        where = f"network.partitions.{k}"
        if not part.end > part.start:
            raise GateError(f"{where}.end", f"{part.end} is not after start = {part.start}")
        seen: set[int] = set()
        for g, group in enumerate(part.groups):
            unknown = set(group) - ids
            if unknown:
                raise GateError(f"{where}.groups.{g}", f"unknown agent(s) {sorted(unknown)} (ids {sorted(ids)})")
            if seen & set(group):
                raise GateError(f"{where}.groups.{g}", f"agent(s) {sorted(seen & set(group))} in two groups")
            seen |= set(group)
