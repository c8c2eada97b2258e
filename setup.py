"""The one thing pyproject.toml cannot say without an experimental setuptools table: the compiled envelope
(bus/_envelope.c, decisions D99), CPython's C API only. `pip install -e .` builds it in place, next to
bus/envelope.py. Warnings are shown, not errors: another compiler's new warning must not stop an install;
the suite compiles it with warnings as errors (tests/bus/test_envelope.py): it parses network frames."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("bus._envelope", ["bus/_envelope.c"], extra_compile_args=["-Wall", "-Wextra"])])
