"""The SQP's CasADi functions as C: generated and compiled once per problem, cached on disk.

A solver's functions are keyed by a hash of what defines them: the serialized
NLP (cost and constraints, before differentiation), the code that
differentiates it, the CasADi version and the compiler's flags. A warm cache
loads the shared library (``ca.external``): no differentiation, no code
generation, no compiler at process start. A cold cache answers None and the
caller evaluates its functions in the CasADi VM (about 7x slower for the
Hessian); the compile runs beside it, in a detached process (``background``)
or before the call returns (``wait``). One process compiles a key at a time
(an exclusive lock per key); the library lands by an atomic rename, so 20
agents starting at once never load a half-written file. Without a compiler
the VM is used, logged once per process and counted in ``vm_fallbacks``.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib
import logging
import os
import shutil
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path

import casadi as ca

log = logging.getLogger("dnmpc.codegen")

CACHE_ENV = "DNMPC_CODEGEN_CACHE"  # cache folder; default ~/.cache/dnmpc/codegen
MODE_ENV = "DNMPC_CODEGEN"  # the default Codegen mode
# -O1: the AUV's Hessian at Np = 20 runs in 0.11 ms against 0.44 at -O0 and 0.51 in the VM, and
# compiles in 25 s of CPU against 6 s (-O2: 0.15 ms wall under load, 91 s), once per problem.
CFLAGS = ("-O1", "-fPIC", "-shared")
vm_fallbacks: Counter[str] = Counter()  # why a solver ran in the VM: "no C compiler", "compile failed ..."


class Codegen(StrEnum):
    off = "off"  # the CasADi VM always
    background = "background"  # cold cache: the VM now, the library for the next process
    wait = "wait"  # cold cache: compile, then load (benchmarks)


def default_mode() -> Codegen:
    value = os.environ.get(MODE_ENV, Codegen.background.value)
    try:
        return Codegen(value)
    except ValueError:
        raise ValueError(f"{MODE_ENV}: expected one of {[m.value for m in Codegen]}, got {value!r}") from None


def cache_dir() -> Path:
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "dnmpc" / "codegen")


def key(defining: ca.Function, recipe: str) -> str:
    """Hash of a defining function and of the recipe (source text) deriving the compiled ones from it."""
    h = hashlib.sha256()
    for part in (ca.__version__, " ".join(CFLAGS), recipe, defining.serialize()):
        h.update(part.encode())
    return h.hexdigest()[:32]


def load(k: str, names: list[str]) -> list[ca.Function] | None:
    """The compiled functions of key k, or None if the cache does not hold them (yet)."""
    lib = cache_dir() / f"{k}.so"
    if not lib.exists():
        return None
    return [ca.external(name, str(lib)) for name in names]


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")


def _fallback(reason: str) -> None:
    if not vm_fallbacks[reason]:
        log.warning("codegen: %s: the SQP's functions run in the CasADi VM", reason)
    vm_fallbacks[reason] += 1


def submit(k: str, defining: ca.Function, recipe: Callable[[ca.Function], list[ca.Function]], names: list[str],
           mode: Codegen) -> list[ca.Function] | None:
    """Compile key k, the functions ``recipe(defining)`` called names, as mode says; the loaded functions
    if compiled now.

    In the background the detached process rebuilds them from the serialized defining function, so
    an agent on a cold cache neither generates the C (1.2 s, 4 MB for the AUV) nor waits for it."""
    if _compiler() is None:
        _fallback("no C compiler")
        return None
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    if (folder / f"{k}.log").exists():  # the compiler's errors: not retried by every process start
        _fallback(f"compile failed (see {folder / k}.log)")
        return None
    if mode is Codegen.background:
        if _compiling(k):  # 20 agents starting at once start one compiler, not 20
            return None
        _atomic_write(folder / f"{k}.nlp", defining.serialize())
        subprocess.Popen([sys.executable, "-m", "agents.ocp.codegen", k, f"{recipe.__module__}:{recipe.__name__}"],
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
        return None
    if not compile_key(k, lambda: recipe(defining), block=True):
        _fallback("compile failed")
        return None
    return load(k, names)


def _compiling(k: str) -> bool:
    with open(cache_dir() / f"{k}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        return False  # closing the file releases the lock


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def compile_key(k: str, build: Callable[[], list[ca.Function]], block: bool) -> bool:
    """Compile the functions ``build()`` of key k unless its library exists; True if the library exists
    after. Without ``block``, a compile of k already running elsewhere is left to finish alone."""
    folder = cache_dir()
    lib, src = folder / f"{k}.so", folder / f"{k}.c"
    with open(folder / f"{k}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        except BlockingIOError:
            return False
        if lib.exists():
            return True
        gen = ca.CodeGenerator(f"dnmpc_{k}", {"with_header": False})  # the name must be a C identifier
        for f in build():
            gen.add(f)
        _atomic_write(src, gen.dump())
        tmp = folder / f"{k}.so.{os.getpid()}"
        r = subprocess.run([_compiler() or "cc", *CFLAGS, str(src), "-o", str(tmp)], capture_output=True, text=True)
        src.unlink()
        if r.returncode != 0:
            (folder / f"{k}.log").write_text(r.stderr)
            tmp.unlink(missing_ok=True)
            return False
        os.replace(tmp, lib)
        return True


def _compile_in_background(k: str, recipe_name: str) -> None:
    """python -m agents.ocp.codegen KEY MODULE:FUNCTION, started by submit()."""
    module, _, name = recipe_name.partition(":")
    recipe = getattr(importlib.import_module(module), name)
    nlp = cache_dir() / f"{k}.nlp"
    defining = ca.Function.deserialize(nlp.read_text())
    compile_key(k, lambda: recipe(defining), block=False)
    nlp.unlink(missing_ok=True)


if __name__ == "__main__":
    _compile_in_background(sys.argv[1], sys.argv[2])
