"""The live view in a real headless chromium, attached to a real run (`dnmpc up --view`): it shows
every vehicle moving, updates at least 5 times a second, and its "kill agent 2" button kills agent 2
through the supervisor's fault machinery, which records it in summary.faults (a partition too). The run
is keyed: the view reads without the key and seals its requests with the run's key file."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

from bus.messages import FaultRequest, MessageError, decode_fault_request, encode_fault_request
from bus.session import free_endpoint
from supervisor.reports.page import fault_table
from supervisor.view.fleet_state import FleetState, ViewConfig
from tests.helpers import open_page

TRIANGLE = "scenarios/triangle.toml"  # shipped on nnlm:8: no torch import, and the codec is not what the view shows

RUN_TIMEOUT_S = 300
START_TIMEOUT_MS = 120_000  # agents' start-up (CasADi, torch) on a loaded machine
MIN_UPDATES_PER_S = 5.0  # the target


def free_port() -> int:
    return int(free_endpoint().rsplit(":", 1)[1])


def wait_http(url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            urllib.request.urlopen(url, timeout=1).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def positions(page) -> dict[str, tuple[float, float]]:
    return page.evaluate("""Object.fromEntries([...document.querySelectorAll('g.vehicle[data-agent]')]
        .map(g => [g.dataset.agent, [Number(g.dataset.x), Number(g.dataset.y)]]))""")


@pytest.mark.integration
def test_view_shows_the_fleet_moving_and_its_kill_button_kills(browser, tmp_path):
    port, out = free_port(), tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "supervisor.cli", "up", str(TRIANGLE),
                             "--clock", "wall", "--duration", "8", "--seed", "1", "--view", str(port),
                             "--out", str(out), "--no-figures"],  # the page's fault table is drawn below
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_http(f"http://127.0.0.1:{port}/", 60)
        page, errors = open_page(browser, f"http://127.0.0.1:{port}/")
        page.wait_for_function("document.querySelectorAll('g.vehicle[data-agent]').length === 3 && "
                               "window.viewStats.last.t > 0.5", timeout=START_TIMEOUT_MS)
        before, n0, w0 = positions(page), page.evaluate("window.viewStats.updates"), time.monotonic()
        page.wait_for_timeout(2000)
        after, n1, w1 = positions(page), page.evaluate("window.viewStats.updates"), time.monotonic()
        assert set(before) == set(after) == {"1", "2", "3"}
        for i in before:  # the triangle cruises at 2 m/s: two seconds move every vehicle
            assert abs(after[i][0] - before[i][0]) + abs(after[i][1] - before[i][1]) > 0.5, i
        assert (n1 - n0) / (w1 - w0) >= MIN_UPDATES_PER_S
        transform, theta = page.evaluate("""[document.querySelector('g.vehicle[data-agent="1"]')
            .getAttribute('transform'), window.viewStats.last.agents['1'].theta]""")  # one instant of the page
        heading = float(re.search(r"rotate\(([-\d.e]+)\)", transform).group(1))
        assert heading == pytest.approx(math.degrees(theta), abs=1e-6)
        assert page.locator("g.vehicle circle.rmin").first.get_attribute("r") == "5"  # R_min of the scenario
        assert page.locator("line.edge").count() == 6  # the triangle's directed links
        page.click("text=kill agent 2")
        page.click("text=isolate agent 3 2 s")
        page.wait_for_function("document.getElementById('log').textContent.includes('kill_agent') && "
                               "document.getElementById('log').textContent.includes('partition')")
        assert errors == []
        output, _ = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, output[-3000:]
    s = json.loads((out / "summary.json").read_text())
    # a keyed run: the view read it without the key and its requests, sealed with it, were all taken
    assert s["authenticated"] is True and "fault_request" not in s["rejected"]["supervisor"]["by_kind"]
    kills = [f for f in s["faults"] if f["action"] == "kill_agent"]
    agent2 = [p for p in s["processes"] if p["role"] == "agent" and p["id"] == 2]
    assert len(kills) == 1 and kills[0]["id"] == 2 and kills[0]["requested"] is True
    assert kills[0]["pid"] == agent2[0]["pid"] and agent2[0]["exit_code"] == -9  # SIGKILLed by the launcher
    assert [p["exit_code"] for p in s["processes"] if p["role"] == "view"] == [0]
    cut = [f for f in s["faults"] if f["action"] == "partition"]
    assert len(cut) == 1 and cut[0]["groups"] == [[3], [1, 2]] and cut[0]["end"] == pytest.approx(cut[0]["t"] + 2)
    assert cut[0]["lost_link"] > 0  # agent 1 went on sending to 3 (2 is down)
    page_text = fault_table(s["faults"])  # the table of faults on the run's page lists both
    kill_row = re.search(r"<td>kill_agent</td><td>agent 2</td><td>([^<]*)</td>", page_text).group(1)
    assert f"pid {agent2[0]['pid']}" in kill_row and "requested True" in kill_row
    assert "<td>partition</td><td>[3] | [1, 2]</td>" in page_text


def test_fault_requests_are_checked_both_ways():
    r = FaultRequest(seq=3, action="cut_link", id=1, to=2, seconds=2.0)
    assert decode_fault_request(encode_fault_request(r)) == r
    with pytest.raises(MessageError, match="action"):
        decode_fault_request(encode_fault_request(FaultRequest(seq=1, action="kill_everyone")))
    with pytest.raises(MessageError, match="seconds"):
        decode_fault_request(encode_fault_request(FaultRequest(seq=1, action="stall_supervisor", seconds=-1.0)))


def test_fleet_state_dates_deliveries_and_counts_losses():
    from bus.keys import RunKeys
    from bus.messages import Measurement, encode_measurement

    keys = RunKeys("r")
    st = FleetState(ViewConfig("r", r_min=5.0, horizon=1.0, edges=((1, 2), (1, 3))))

    def measure(i, t, x):
        st.feed(keys.measure(i), encode_measurement(Measurement(step=0, t_ref=t, x=(x, 0.0, 0.0), n_deliveries=0)),
                t)

    measure(1, 0.0, 0.0)
    measure(2, 0.0, 6.0)
    st.feed(keys.plan(1), b"plan-a", 0.0)  # sent at 0.0 to 2 and 3
    measure(1, 0.3, 0.1)
    st.feed(keys.deliver(2), b"plan-a", 0.3)  # delivered to 2 at 0.3; never to 3
    measure(1, 1.5, 0.2)  # past the horizon: the plan to 3 is lost
    s = st.snapshot()
    by = {(e["from"], e["to"]): e for e in s["edges"]}
    assert by[(1, 2)]["delay"] == pytest.approx(0.3) and by[(1, 2)]["delivered"] == 1 and by[(1, 2)]["lost"] == 0
    assert by[(1, 3)]["lost"] == 1 and by[(1, 3)]["last_lost_t"] == 0.0
    assert s["min_separation"] == pytest.approx(5.8) and s["rtf"] == pytest.approx(1.0)
    st.feed(keys.measure(1), b"\x00junk", 2.0)
    assert st.snapshot()["malformed"] == 1


def test_view_without_the_run_key_shows_no_fault_buttons_and_refuses_requests(browser):
    """A view given no key (`dnmpc view` without --key-file) only watches: the supervisor would refuse
    its unsealed requests, so the page says the buttons are disabled and /fault refuses."""
    import threading

    import uvicorn

    from bus.keys import RunKeys
    from bus.messages import Measurement, encode_measurement
    from supervisor.view.server import FAULTS_OFF, app

    state = FleetState(ViewConfig("r"))
    state.feed(RunKeys("r").measure(1), encode_measurement(Measurement(step=0, t_ref=0.5, x=(1.0, 2.0, 0.0),
                                                                         n_deliveries=0)), 0.0)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app(state, None), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        wait_http(f"http://127.0.0.1:{port}/", 20)
        page, errors = open_page(browser, f"http://127.0.0.1:{port}/")
        page.wait_for_function("document.querySelectorAll('g.vehicle[data-agent]').length === 1")
        assert page.locator("#faults").is_hidden() and not page.locator("text=kill agent 1").is_visible()
        assert page.locator("#faults-off").text_content() == FAULTS_OFF
        request = urllib.request.Request(f"http://127.0.0.1:{port}/fault", method="POST",
                                         data=json.dumps({"action": "kill_agent", "id": 1}).encode(),
                                         headers={"content-type": "application/json"})
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(request, timeout=5)
        assert refused.value.code == 403
        assert errors == []
    finally:
        server.should_exit = True
        thread.join(timeout=10)
