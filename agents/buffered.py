"""CasADi Functions evaluated through their buffer API, into numpy arrays bound once.

A call through CasADi's Python wrapper converts every argument and result to DM and back, which
cost about as much as the evaluation itself (0.46 against 0.15 ms for the SQP's QP, 330 against
54 us for the OCP's trajectory, about 0.1 ms for a vehicle's fleet output; decisions D53, D71, D77);
through the buffer it costs about a microsecond, and the numbers are the same evaluation's.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class Buffered:
    """One Function's arguments and results as arrays (``args``, ``res``, flat, column-major as CasADi
    stores them). Not for sharing across threads: its arrays are its state."""

    def __init__(self, f: ca.Function):
        if not all(f.sparsity_in(k).is_dense() for k in range(f.n_in())):
            raise ValueError(f"Buffered: {f.name()} has a sparse input; dense vectors only")
        if not all(f.sparsity_out(k).is_dense() for k in range(f.n_out())):  # a structural zero: densified
            mx = f.mx_in()
            f = ca.Function(f.name(), mx, [ca.densify(o) for o in f.call(mx)])
        self.function = f
        self.args = [np.zeros(f.nnz_in(k)) for k in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(k)) for k in range(f.n_out())]
        self._shapes = [f.size_out(k) for k in range(f.n_out())]
        self._buf, self._eval = f.buffer()  # the buffer must live as long as its trigger
        for k, a in enumerate(self.args):
            self._buf.set_arg(k, memoryview(a))
        for k, r in enumerate(self.res):
            self._buf.set_res(k, memoryview(r))

    def run(self) -> None:
        """Evaluate on what ``args`` hold now, into ``res``."""
        self._eval()

    def __call__(self, *args) -> list[np.ndarray]:
        """The results at ``args``, in the Function's shapes (copies, so callers may keep them); the
        arguments after those given keep the values they had (zeros at first)."""
        for dst, src in zip(self.args[: len(args)], args, strict=True):
            dst[:] = np.ravel(src, order="F")
        self._eval()
        return [r.reshape(s, order="F").copy() for r, s in zip(self.res, self._shapes, strict=True)]
