"""The run's and the sweep's index.html: formatted verdicts and tables, figures inline, no console errors
in a real headless chromium."""

from __future__ import annotations

from supervisor.reports.page import fault_timeline, fmt, verdicts
from tests.helpers import open_page

FIGURES = ("trajectory", "states", "distances", "delays", "controls_costs", "small_gain")


def test_run_page_in_chromium(browser, triangle_run):
    s = triangle_run.summary
    page, errors = open_page(browser, (triangle_run.dir / "index.html").as_uri())
    assert errors == []
    for name in FIGURES:  # each figure inline, drawn (paths inside its SVG)
        assert page.locator(f'figure[data-figure="{name}"] svg path').count() > 10, name
    separation = page.locator('.verdict:has-text("Separation")')
    assert ("PASS" in separation.inner_text()) == (s["min_separation"] >= s["r_min"] and s["collisions"] == 0)
    formation = page.locator('.verdict:has-text("Formation")').inner_text()
    assert ("PASS" in formation) == (s["formation_error"]["rms_after_settle"] <= 1.0)  # the scenario's default
    rows = page.locator("h2:has-text('Agents') + table tbody tr")
    assert rows.count() == 3
    solves = [int(rows.nth(k).locator("td").nth(1).inner_text()) for k in range(3)]
    assert sum(solves) == s["solves"]
    rss = [rows.nth(k).locator("td").nth(8).inner_text() for k in range(3)]
    assert all(v.endswith("MB") for v in rss), rss  # the launcher's samples of every agent
    assert page.locator("svg.timeline").count() == 1


def test_sweep_page_in_chromium(browser, triangle_sweep):
    out, table = triangle_sweep
    page, errors = open_page(browser, (out / "index.html").as_uri())
    assert errors == []
    assert page.locator('figure[data-figure="sweep"] svg path').count() > 10
    rows = page.locator("h2:has-text('Cells') + table tbody tr")
    assert rows.count() == len(table)
    safe = table.loc[0, "min_separation"] >= table.loc[0, "r_min"] and table.loc[0, "collisions"] == 0
    assert rows.nth(0).locator("td").last.inner_text() == ("PASS" if safe else "FAIL")


def test_faults_on_the_timeline_by_lane_and_time():
    faults = [{"t": 1.0, "action": "kill_agent", "id": 2}, {"t": 2.0, "action": "partition", "end": 4.0,
                                                             "groups": [[1], [2, 3]]}]
    svg = fault_timeline(faults, 10.0, [1, 2, 3])
    # lanes 26 px apart (centres 17, 43, 69, 95): agents 1, 2, 3, the network; x from 150 to 890 over 10 s
    assert '<circle class="fault" data-action="kill_agent" cx="224.0" cy="43.0"' in svg
    assert '<rect class="fault" data-action="partition" x="298.0" y="88.0" width="148.0"' in svg


def test_verdicts_judge_against_r_min_and_the_target():
    s = {"min_separation": 4.9, "r_min": 5.0, "collisions": 3, "formation_error": {"rms_after_settle": 0.5},
         "constraint_violations": 0}
    html = verdicts(s, formation_target=0.4)
    assert html.count('data-verdict="fail"') == 2 and html.count('data-verdict="pass"') == 1
    assert fmt(0.123456, "m") == "0.123&nbsp;m" and fmt(None) == "&ndash;" and fmt(float("inf")) == "&infin;"
