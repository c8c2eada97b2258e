"""`dnmpc sweep ... --scheduler ADDRESS`: a sweep's cells as tasks of a Dask distributed cluster.

Each cell is one task: whichever worker takes it runs the cell's `dnmpc up`
(sweep.run_cell, the local sweep's own) in a temporary directory and returns
that directory as a gzip'd tar archive, which is unpacked here into the
sweep directory as if the cell had run here; the table is then collected as
for a local sweep, and a resumed sweep skips the cells it already holds.
Workers need no shared file system, only dnmpc installed in the Python
environment they run in. A `dnmpc up` is several processes: start each
worker with `--nthreads 1` (one cell at a time) unless it has cores to spare.
Dask is imported here only: an agent never loads it.
"""

from __future__ import annotations

import io
import tarfile
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

from supervisor.experiments.sweep import Cell, SweepError, row, run_cell

CONNECT_TIMEOUT_S = 20.0
WORKER_FILE = "worker.txt"  # in a cell's directory: the address of the worker that ran it


def run_on_worker(doc: dict, cell: Cell, duration: float | None, source: str, figures: bool) -> bytes:
    """On a worker: the cell's run in a temporary directory, returned as a tar.gz of its directory."""
    from distributed import get_worker

    with tempfile.TemporaryDirectory(prefix="dnmpc-cell-") as tmp:
        run_cell(doc, cell, Path(tmp), duration, source, figures)
        folder = Path(tmp) / cell.name
        (folder / WORKER_FILE).write_text(get_worker().address + "\n")
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            tar.add(folder, arcname=cell.name)
        return buf.getvalue()


def _unpack(archive: bytes, out: Path, cell: Cell) -> None:
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        names = {m.name.split("/", 1)[0] for m in tar.getmembers()}
        if names != {cell.name}:
            raise SweepError(f"{cell.name}: the worker returned {sorted(names)}, not the cell's directory")
        tar.extractall(out, filter="data")  # the "data" filter refuses links and paths out of ``out``


def run_on_cluster(address: str, doc: dict, todo: list[Cell], out: Path, duration: float | None,
                   source: str, figures: bool) -> Iterator[dict]:
    """Each cell of ``todo`` without a summary under ``out`` as a task on the scheduler at ``address``;
    yields every cell's row (finished ones first) as its directory lands under ``out``."""
    from distributed import Client, as_completed

    pending = []
    for c in todo:
        if (out / c.name / "run" / "summary.json").exists():
            yield row(out / c.name)
        else:
            pending.append(c)
    if not pending:
        return
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except OSError as exc:
        raise SweepError(f"--scheduler {address}: {exc}") from exc
    with client:
        # a key of its own per task: two sweeps on one scheduler never share a cell's result
        futures = {client.submit(run_on_worker, doc, c, duration, source, figures,
                                 key=f"dnmpc-{c.name}-{uuid.uuid4().hex}"): c for c in pending}
        for future in as_completed(futures):
            cell = futures[future]
            try:
                archive = future.result()
            except Exception as exc:  # the task failed on its worker (a run's own failure is a row)
                raise SweepError(f"{cell.name}: failed on its worker: {type(exc).__name__}: {exc}") from exc
            _unpack(archive, out, cell)
            yield row(out / cell.name)
