"""Key handling on the command line: supervisor and agent need --key-file or an explicit --insecure,
and `dnmpc up` hands its children a fresh key by a 0600 file's path, never by value."""

from __future__ import annotations

import re
import stat
from pathlib import Path

import pytest

from bus.run_key import read_key_file
from supervisor import cli
from supervisor.launch import commands, launcher

TRIANGLE = "scenarios/triangle.toml"


@pytest.mark.parametrize("args, match", [
    ([], "--key-file PATH is required"),
    (["--key-file", "k", "--insecure"], "give one of them"),
    (["--key-file", "/nonexistent/run.key"], "cannot read it"),
])
@pytest.mark.parametrize("command", [["agent", TRIANGLE, "--id", "1"], ["supervisor", TRIANGLE]])
def test_a_run_key_or_insecure_is_required(command, args, match, tmp_path, capsys):
    code = cli.main([*command, *args, *(["--out", str(tmp_path)] if command[0] == "supervisor" else [])])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and match in err[0], err


def test_insecure_says_so(capsys):
    assert commands.run_key("", True, "agent 1") is None
    assert "not authenticated" in capsys.readouterr().err


def test_up_hands_a_fresh_key_file_to_its_children(monkeypatch, tmp_path):
    seen = []

    def children(*args):  # instead of starting processes: what they would be told, and the file then
        auth = args[-1]
        assert auth[0] == "--key-file" and not any(re.fullmatch(r"[0-9a-f]{64}", a) for a in auth)
        path = Path(auth[1])
        seen.append((path, stat.S_IMODE(path.stat().st_mode), stat.S_IMODE(path.parent.stat().st_mode),
                     read_key_file(path)))
        return 0

    monkeypatch.setattr(launcher, "_up", children)
    for _ in range(2):
        assert launcher.up(TRIANGLE, [1, 2, 3], "triangle", 1, 1.0, tmp_path) == 0
    (p1, mode1, dir1, key1), (p2, _, _, key2) = seen
    assert mode1 == 0o600 and dir1 == 0o700 and key1 != key2  # private, and fresh per run
    assert not p1.exists() and not p2.exists()  # gone with the run


def test_up_insecure_passes_it_on_and_says_so(monkeypatch, tmp_path, capsys):
    told = []
    monkeypatch.setattr(launcher, "_up", lambda *args: told.append(args[-1]) or 0)
    assert launcher.up(TRIANGLE, [1, 2, 3], "triangle", 1, 1.0, tmp_path, insecure=True) == 0
    assert told == [["--insecure"]] and "not authenticated" in capsys.readouterr().err
