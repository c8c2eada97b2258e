"""The CLI contract: one-line errors with non-zero exit codes, JSON alone on stdout."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def dnmpc(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "supervisor.cli", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args", [["bench", "nope"], ["bench", "codecs", "--plans", "x"],
                                  ["bench", "codecs", "--plans", "0"], ["frobnicate"]])
def test_bad_arguments_give_one_line(args):
    r = dnmpc(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("dnmpc: error: ")
    assert r.stdout == ""


@pytest.mark.long
def test_bench_codecs_json_is_one_object():
    # its own process: what C++ code (IPOPT, CasADi plugins) writes to file descriptor 1 must not reach stdout either
    r = dnmpc("bench", "codecs", "--plans", "3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # the whole stdout is one JSON document
    specs = {row["codec"] for row in out["codecs"]}
    assert {"raw64", "raw32", "f16", "nn:8"} <= specs
    for row in out["codecs"]:
        assert row["n"] == 6 and row["np"] in (20, 40)
        assert row["raw_bytes"] == 8 * 6 * row["np"]
        assert row["reduction"] == pytest.approx(1 - row["bytes"] / row["raw_bytes"], abs=1e-4)


def test_exit_codes_of_commands_reach_the_shell(tmp_path):
    """A command that ends with typer.Exit(code) must exit with that code, not 0."""
    r = dnmpc("design", "scenarios/v5.toml", "--agent", "9")
    assert r.returncode == 1 and "no such agent" in r.stderr
    r = dnmpc("up", "scenarios/oscillator.toml")
    assert r.returncode == 1 and "single-system scenario" in r.stderr
