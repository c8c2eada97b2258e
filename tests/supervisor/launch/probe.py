"""Small TCP programs the namespace tests run inside namespaces (``python -m ... probe CMD``).

    sink PORT          accept one connection, read to EOF, print {"bytes", "seconds"} (first to last byte)
    source HOST PORT S send as fast as possible for S seconds
    connect HOST PORT  one connect with a 1 s timeout; print "ok" or the error's errno name
    echo PORT          echo every connection's bytes back, forever
"""

from __future__ import annotations

import errno
import json
import socket
import sys
import threading
import time


def _listen(port: int) -> socket.socket:
    s = socket.create_server(("0.0.0.0", port))
    print("listening", flush=True)
    return s


def sink(port: int) -> None:
    conn, _ = _listen(port).accept()
    n, first, last = 0, None, None
    while chunk := conn.recv(65536):
        now = time.monotonic()
        first = first or now
        last, n = now, n + len(chunk)
    print(json.dumps({"bytes": n, "seconds": last - first}), flush=True)


def source(host: str, port: int, seconds: float) -> None:
    with socket.create_connection((host, port), timeout=5) as s:
        block, end = b"x" * 16384, time.monotonic() + seconds
        while time.monotonic() < end:
            s.sendall(block)


def connect(host: str, port: int) -> None:
    try:
        with socket.create_connection((host, port), timeout=1.0) as s:
            s.sendall(b"hi\n")
            print("ok" if s.recv(3) == b"hi\n" else "bad echo", flush=True)
    except TimeoutError:
        print("ETIMEDOUT", flush=True)
    except OSError as exc:
        print(errno.errorcode.get(exc.errno, str(exc)), flush=True)


def echo(port: int) -> None:
    server = _listen(port)

    def serve(conn: socket.socket) -> None:
        with conn:
            while chunk := conn.recv(4096):
                conn.sendall(chunk)

    while True:
        threading.Thread(target=serve, args=(server.accept()[0],), daemon=True).start()


if __name__ == "__main__":
    cmd, *args = sys.argv[1:]
    {"sink": lambda p: sink(int(p)), "source": lambda h, p, s: source(h, int(p), float(s)),
     "connect": lambda h, p: connect(h, int(p)), "echo": lambda p: echo(int(p))}[cmd](*args)
