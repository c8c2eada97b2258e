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


def open_page(browser, url: str):
    """A new browser page at ``url`` and the list its console errors and uncaught exceptions go to."""
    page = browser.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url)
    return page, errors
