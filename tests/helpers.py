"""Helpers shared by tests."""

from __future__ import annotations

from pathlib import Path


def scenario_variant(tmp_path: Path, source: str, old: str, new: str, name: str = "variant.toml") -> Path:
    """A copy of a shipped scenario with one passage replaced. Fails when the passage is not
    there, so a test never silently runs the unmodified scenario."""
    text = Path(source).read_text()
    assert old in text, f"{source}: {old!r} not found"
    path = tmp_path / name
    path.write_text(text.replace(old, new))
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
