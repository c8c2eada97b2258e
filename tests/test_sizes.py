"""The size limits (module 300, class 150, function 60 lines) as tests/sizes.py checks them."""

from __future__ import annotations

from pathlib import Path

from tests import sizes

# Being split on other branches this session (issue 14); the merge that lands each one drops it here.
IN_FLIGHT = {"agents/ocp/solver.py"}


def test_the_checker_counts_each_part_from_its_first_to_its_last_line(tmp_path):
    body = "\n".join(f"    x{k} = {k}" for k in range(sizes.FUNCTION_LINES - 1))
    src = f"def fits():\n{body}\n\n\ndef over():\n{body}\n    y = 0\n"
    path = tmp_path / "m.py"
    path.write_text(src)
    found = list(sizes.oversized(path))
    assert found == [f"{path}:{sizes.FUNCTION_LINES + 3} function over: {sizes.FUNCTION_LINES + 1} lines "
                     f"(limit {sizes.FUNCTION_LINES})"]
    path.write_text("\n" * sizes.MODULE_LINES + "x = 1\n")
    assert list(sizes.oversized(path)) == [f"{path}:1 module: {sizes.MODULE_LINES + 1} lines "
                                           f"(limit {sizes.MODULE_LINES})"]


def test_nothing_in_the_repository_is_over_the_limits():
    over = [line for m in sizes.modules([sizes.ROOT / p for p in sizes.PACKAGES]) for line in sizes.oversized(m)
            if Path(m).relative_to(sizes.ROOT).as_posix() not in IN_FLIGHT]
    assert over == []
