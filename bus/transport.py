"""The transport seam: what the supervisor and the agents need of a bus, with two implementations.

ZenohTransport wraps a Zenoh session (bus/session.py); MemoryTransport is
one in-process hub with the same semantics (key expressions with * and **,
liveliness tokens with history), for unit tests of the supervisor and the
agent that run in milliseconds instead of through OS processes. Callbacks
only queue or note, as in bus/session.py's Inbox: no heavy work in them.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Protocol

import zenoh

from bus.session import publisher

OnSample = Callable[[str, bytes], None]
OnAlive = Callable[[str, bool], None]  # key, token present


class Handle(Protocol):
    def undeclare(self) -> None: ...


class Publisher(Protocol):
    def put(self, data: bytes) -> None: ...


class Transport(Protocol):
    def publisher(self, key: str) -> Publisher: ...
    def subscribe(self, key: str, on_sample: OnSample) -> Handle: ...
    def token(self, key: str) -> Handle: ...
    def watch_alive(self, key: str, on_alive: OnAlive) -> Handle: ...  # current tokens first (history)


class Inbox:
    """Samples of one or more key expressions, queued in arrival order by the transport's thread
    for the caller's thread."""

    def __init__(self, transport: Transport, *keys: str):
        self._queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        put = self._queue.put
        self._subs = [transport.subscribe(key, lambda k, data: put((k, data))) for key in keys]

    def get(self, timeout: float | None = None) -> tuple[str, bytes] | None:
        """The next (key, payload), or None when ``timeout`` passes first."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain(self) -> list[tuple[str, bytes]]:
        """Everything queued now, oldest first, without waiting."""
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


class ZenohTransport:
    def __init__(self, session: zenoh.Session):
        self.session = session

    def publisher(self, key: str) -> Publisher:
        return publisher(self.session, key)

    def subscribe(self, key: str, on_sample: OnSample) -> Handle:
        return self.session.declare_subscriber(key, lambda s: on_sample(str(s.key_expr), s.payload.to_bytes()))

    def token(self, key: str) -> Handle:
        return self.session.liveliness().declare_token(key)

    def watch_alive(self, key: str, on_alive: OnAlive) -> Handle:
        return self.session.liveliness().declare_subscriber(
            key, lambda s: on_alive(str(s.key_expr), str(s.kind) == "SampleKind.PUT"), history=True)


def matches(expr: str, key: str) -> bool:
    """Zenoh's key-expression rule on chunks: * is one chunk, ** any number of them (none too)."""
    def walk(e: list[str], k: list[str]) -> bool:
        if not e:
            return not k
        if e[0] == "**":
            return any(walk(e[1:], k[n:]) for n in range(len(k) + 1))
        return bool(k) and (e[0] == "*" or e[0] == k[0]) and walk(e[1:], k[1:])
    return walk(expr.split("/"), key.split("/"))


class _Declared:
    def __init__(self, table: dict, item):
        self._table, self._item = table, item
        table[id(self)] = item

    def undeclare(self) -> None:
        self._table.pop(id(self), None)


class MemoryTransport:
    """One in-process hub: every participant of a test shares the same instance."""

    def __init__(self):
        self._lock = threading.RLock()
        self._subs: dict[int, tuple[str, OnSample]] = {}
        self._watchers: dict[int, tuple[str, OnAlive]] = {}
        self._tokens: dict[int, str] = {}

    def publisher(self, key: str) -> Publisher:
        hub = self

        class _Pub:
            def put(self, data: bytes) -> None:
                with hub._lock:
                    subs = [cb for expr, cb in hub._subs.values() if matches(expr, key)]
                for cb in subs:
                    cb(key, bytes(data))
        return _Pub()

    def subscribe(self, key: str, on_sample: OnSample) -> Handle:
        with self._lock:
            return _Declared(self._subs, (key, on_sample))

    def _alive(self, key: str, present: bool) -> None:
        with self._lock:
            watchers = [cb for expr, cb in self._watchers.values() if matches(expr, key)]
        for cb in watchers:
            cb(key, present)

    def token(self, key: str) -> Handle:
        hub = self
        with self._lock:
            declared = _Declared(self._tokens, key)
        self._alive(key, True)

        class _Token:
            def undeclare(self) -> None:
                declared.undeclare()
                hub._alive(key, False)
        return _Token()

    def watch_alive(self, key: str, on_alive: OnAlive) -> Handle:
        with self._lock:
            declared = _Declared(self._watchers, (key, on_alive))
            present = [k for k in self._tokens.values() if matches(key, k)]
        for k in present:  # history: the tokens already there
            on_alive(k, True)
        return declared
