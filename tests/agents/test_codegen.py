"""The SQP's compiled functions: the same answers as the CasADi VM, built once, loaded from the cache."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
import pytest

from agents.ocp import codegen
from agents.ocp.codegen import Codegen
from agents.ocp.sqp import DenseSqp


def small_nlp(target=(1.0, 2.0)):
    """min |w - target|^2 s.t. w0 + w1 <= p: for (1, 2) and p < 3 the optimum is the projection
    (1 + (p - 3) / 2, 2 + (p - 3) / 2), with multiplier 3 - p."""
    w, p = ca.SX.sym("w", 2), ca.SX.sym("p", 1)
    return w, p, (w[0] - target[0]) ** 2 + (w[1] - target[1]) ** 2, w[0] + w[1] - p


def solve(sqp: DenseSqp, p: float):
    return sqp.solve(np.zeros(2), np.array([p]), np.full(2, -10.0), np.full(2, 10.0), np.array([-np.inf]),
                     np.array([0.0]))


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))
    return tmp_path


def test_compiled_solver_matches_the_closed_form_and_loads_from_the_cache(cache):
    sqp = DenseSqp(*small_nlp(), codegen=Codegen.wait)
    libraries = list(cache.glob("*.so"))
    assert len(libraries) == 1 and not list(cache.glob("*.c"))  # the source goes once compiled
    res = solve(sqp, 1.0)
    assert res.success
    np.testing.assert_allclose(res.w, [0.0, 1.0], atol=1e-8)
    np.testing.assert_allclose(res.lam_g, [2.0], atol=1e-8)  # grad f = 2 (1, 1) at the projection
    stamp = libraries[0].stat().st_mtime_ns
    again = DenseSqp(*small_nlp(), codegen=Codegen.wait)  # the same problem: the cache, no compile
    assert libraries[0].stat().st_mtime_ns == stamp
    assert not again._hess.function.is_a("SXFunction") and list(cache.glob("*.so")) == libraries
    np.testing.assert_array_equal(solve(again, 1.0).w, res.w)


def test_vm_and_compiled_agree(cache):
    DenseSqp(*small_nlp(), codegen=Codegen.wait)
    off = DenseSqp(*small_nlp(), codegen=Codegen.off)
    assert off._hess.function.is_a("SXFunction")  # off: the VM, even with the library there
    vm = solve(off, 0.5)
    compiled = solve(DenseSqp(*small_nlp(), codegen=Codegen.wait), 0.5)
    np.testing.assert_allclose(compiled.w, vm.w, rtol=0, atol=1e-12)
    assert compiled.iterations == vm.iterations


def test_a_background_compile_leaves_the_library_for_the_next_solver(cache):
    vm = DenseSqp(*small_nlp(), codegen=Codegen.background)  # cold: the VM now, gcc in a detached process
    np.testing.assert_allclose(solve(vm, 1.0).w, [0.0, 1.0], atol=1e-8)
    deadline = time.monotonic() + 120
    while not list(cache.glob("*.so")) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert len(list(cache.glob("*.so"))) == 1
    while list(cache.glob("*.nlp")) and time.monotonic() < deadline:  # the compiler process tidies up last
        time.sleep(0.2)
    assert sorted(p.suffix for p in cache.iterdir()) == [".lock", ".so"]
    compiled = DenseSqp(*small_nlp(), codegen=Codegen.background)
    assert not compiled._hess.function.is_a("SXFunction") and vm._hess.function.is_a("SXFunction")
    np.testing.assert_allclose(solve(compiled, 1.0).w, solve(vm, 1.0).w, rtol=0, atol=1e-12)


def test_a_different_problem_gets_its_own_library(cache):
    DenseSqp(*small_nlp(), codegen=Codegen.wait)
    DenseSqp(*small_nlp(target=(1.0, 3.0)), codegen=Codegen.wait)
    assert len(list(cache.glob("*.so"))) == 2


def test_without_a_compiler_the_vm_solves_and_the_fallback_is_counted(cache, monkeypatch, tmp_path_factory):
    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setenv("PATH", str(tmp_path_factory.mktemp("empty")))
    before = codegen.vm_fallbacks["no C compiler"]
    res = solve(DenseSqp(*small_nlp(), codegen=Codegen.wait), 1.0)
    assert res.success
    np.testing.assert_allclose(res.w, [0.0, 1.0], atol=1e-8)
    assert codegen.vm_fallbacks["no C compiler"] == before + 1
    assert not list(cache.glob("*.so"))


def test_a_bad_mode_is_named(monkeypatch):
    monkeypatch.setenv(codegen.MODE_ENV, "fast")
    with pytest.raises(ValueError, match="DNMPC_CODEGEN"):
        codegen.default_mode()


def test_a_failed_compile_is_logged_and_not_retried(cache, monkeypatch, tmp_path_factory):
    fake = tmp_path_factory.mktemp("bin") / "cc"
    fake.write_text("#!/bin/sh\necho 'cc: no such luck' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    res = solve(DenseSqp(*small_nlp(), codegen=Codegen.wait), 1.0)
    np.testing.assert_allclose(res.w, [0.0, 1.0], atol=1e-8)  # the VM solved it
    (log,) = cache.glob("*.log")
    assert "no such luck" in log.read_text() and not list(cache.glob("*.so"))
    fake.write_text(f"#!/bin/sh\ntouch {cache / 'called'}\nexit 1\n")
    DenseSqp(*small_nlp(), codegen=Codegen.wait)
    assert not (cache / "called").exists() and not list(cache.glob("*.so"))
