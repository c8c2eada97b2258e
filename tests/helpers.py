"""Helpers shared by tests."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest

# The session's sweep (tests/conftest.py triangle_sweep): the triangle's first 3 s, seed 1, under its own
# delays U(0.1, 0.6) (cell 0: the shipped scenario as it is) and under U(0.1, 4.0), where most packets
# outlast Delta_bar = 1.67 s. The sweep tests, the API's and the page's share its two runs.
# Tests that train nn:8 (torch: about 2.3 s of CPU to import, then its first L-BFGS fit) share one xdist
# worker, so one process imports it; nnlm:8 has the same network without torch, wherever nn is not under test.
TORCH = pytest.mark.xdist_group("torch")
SWEEP = ("scenarios/triangle.toml", "network.delay.high=0.6,4.0", [1], 3.0)  # scenario, --param, seeds, duration


def scenario_variant(tmp_path: Path, source: str, old: str, new: str, name: str = "variant.toml") -> Path:
    """A copy of a shipped scenario with one passage replaced. Fails when the passage is not
    there, so a test never silently runs the unmodified scenario."""
    text = Path(source).read_text()
    assert old in text, f"{source}: {old!r} not found"
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def line_fleet(tmp_path: Path, n: int, codec: str = "nnlm:8", extra: str = "") -> Path:
    """v5's settings with ``n`` AUVs in a column behind the leader (15 apart on its 45-degree heading),
    each receiving from the ones beside it: a fleet of any size for the launcher's tests. ``extra``:
    top-level TOML lines (e.g. supervisor_timeout = 1.0)."""
    text = Path("scenarios/v5.toml").read_text()
    head, rest = text.split("[[agents]]", 1)
    tail = rest[rest.index("[network]"):]
    head = head.replace('name = "v5"', f'name = "line{n}"').replace('codec = "nnlm:8"', f'codec = "{codec}"\n{extra}')
    agents = []
    for k in range(n):
        x = y = -10.6066 * k
        role = 'role = "leader"\n' if k == 0 else ""
        agents.append(f"[[agents]]\nid = {k + 1}\n{role}slot = [{x}, {y}]\n"
                      f"x0 = [{x}, {y}, 0.7853981634, 1.414213562, 1.414213562, 0.0]\n")
    graph = "[graph]\nundirected = [" + ", ".join(f"[{k}, {k + 1}]" for k in range(1, n)) + "]\n\n"
    path = tmp_path / f"line{n}.toml"
    path.write_text(head + "\n".join(agents) + "\n" + graph + tail)
    return path
def corrupt(data, frame: bytes) -> bytes:
    """``frame`` with one corruption drawn by hypothesis (``data`` is st.data()): a bit flip, a
    truncation, an extension or a splice of a few bytes."""
    from hypothesis import strategies as st

    out = bytearray(frame)
    op = data.draw(st.sampled_from(["flip", "truncate", "extend", "splice"]))
    i = data.draw(st.integers(0, len(out) - 1))
    if op == "flip":
        out[i] ^= data.draw(st.integers(1, 255))
    elif op == "truncate":
        out = out[:i]
    elif op == "extend":
        out += data.draw(st.binary(min_size=1, max_size=16))
    else:
        out[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    return bytes(out)


def open_page(browser, url: str):
    """A new browser page at ``url`` and the list its console errors and uncaught exceptions go to."""
    page = browser.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url)
    return page, errors


def until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Wait for ``condition`` (polled every 10 ms) rather than for a fixed time; fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"
        time.sleep(0.01)
