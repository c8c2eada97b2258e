"""CPU by phase (bus/phases.py): what each phase is charged against the thread's own CPU clock."""

import time

from bus.phases import Phases


def spin(seconds: float) -> None:
    """Burn ``seconds`` of this thread's CPU."""
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def test_a_nested_phase_is_charged_to_itself_only():
    cpu = Phases()
    inner = cpu.timed("inner", lambda: spin(0.05))
    outer = cpu.timed("outer", lambda: (spin(0.03), inner(), spin(0.02)))
    outer()
    spin(0.04)  # outside any phase
    s = cpu.seconds()
    # thread CPU clocks tick in microseconds; the calls around the spins cost a few of them
    assert abs(s["inner"] - 0.05) < 5e-3
    assert abs(s["outer"] - 0.05) < 5e-3  # its own 30 + 20 ms, not the inner 50
    assert abs(s["other"] - 0.04) < 5e-3


def test_start_forgets_what_came_before():
    cpu = Phases()
    cpu.timed("solve", lambda: spin(0.02))()
    cpu.start()
    s = cpu.seconds()
    assert "solve" not in s and s["other"] < 5e-3


def test_a_child_of_a_large_parent_reports_its_own_peak_memory():
    """ru_maxrss survives exec (a child of a 200 MB parent said 200 MB); VmHWM is the child's own."""
    import subprocess
    import sys

    ballast = bytearray(200 * 1024 * 1024)
    ballast[::4096] = b"\x01" * len(ballast[::4096])  # touched: resident
    code = "import sys; from bus.phases import peak_rss_mb; sys.stdout.write(str(peak_rss_mb()))"
    child = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    del ballast
    assert 5.0 < child < 100.0  # an interpreter with bus.phases imported, far from the parent's 200 MB

