"""The one thing pyproject.toml cannot say without an experimental setuptools table: the compiled envelope
(bus/_envelope.c, decisions D99), CPython's C API only. Warnings are errors: it parses frames from the
network. `pip install -e .` builds it in place, next to bus/envelope.py."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("bus._envelope", ["bus/_envelope.c"], extra_compile_args=["-Wall", "-Wextra", "-Werror"])])
