"""Agents forked from a pre-imported parent: `dnmpc up`'s way to start 20 of them at once (decisions D59).

An agent started by exec spends about 0.5 s of CPU on its imports (numpy,
casadi, pydantic, the agent's code) before it does anything; twenty at once on
two cores queue for 5 s. The fork server is one process, started by the
launcher with subprocess, that pays those imports once, opens no Zenoh session
and runs no other thread (it checks), then forks one child per agent on the
launcher's request. Each child is its own OS process with its own pid, runs
`dnmpc agent ...` exactly as the command line would (supervisor.cli.main), its
stdout and stderr the pipes the launcher passed (SCM_RIGHTS), and opens its
own session. The server reaps its children and tells the launcher each exit
code; the launcher holds a ``Forked`` for each, answering what it asks of a
``subprocess.Popen`` (pid, stdout, stderr, poll, wait, send_signal, kill).

Protocol: one JSON object per SOCK_SEQPACKET message. Server to launcher:
``{"ready": pid}`` or ``{"error": why}`` once, then ``{"pid": p}`` per spawn
and ``{"exit": p, "code": c}`` per child (c as Popen's returncode: -N for
signal N). Launcher to server: ``{"argv": [...]}`` with the child's stdout
and stderr file descriptors attached.
"""

from __future__ import annotations

import gc
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import traceback

MAX_MESSAGE = 1 << 16
STOP_S = 5.0  # for the server to exit once the launcher is done
REAP_EVERY_S = 0.05  # how soon the launcher hears of an exit; 20 wake-ups a second cost nothing


def _threads() -> int:
    return len(os.listdir("/proc/self/task"))


def _child(sock: socket.socket, argv: list[str], out: int, err: int) -> None:
    """In the forked child: become `dnmpc agent ...` on the given pipes; never returns."""
    code = 1
    try:
        sock.close()
        os.dup2(out, 1)
        os.dup2(err, 2)
        os.close(out)
        os.close(err)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        signal.signal(signal.SIGINT, signal.default_int_handler)  # as an exec'd agent: Ctrl-C stops it
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        sys.argv = ["dnmpc", *argv]
        from supervisor.cli import main

        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: B036 - whatever it was, the child must exit here, said
        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _send(sock: socket.socket, message: dict) -> None:
    try:
        sock.send(json.dumps(message).encode())
    except OSError:  # the launcher is gone: nobody to tell
        pass


def _reap(sock: socket.socket, block: bool = False) -> None:
    """Every child that has exited (``block``: every child, waiting for each), its code told."""
    while True:
        try:
            pid, status = os.waitpid(-1, 0 if block else os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        _send(sock, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})


def serve(fd: int) -> int:
    """The server's loop on the launcher's socket ``fd``, until the launcher closes it."""
    sock = socket.socket(fileno=fd)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the agents; the launcher closes us
    import agents.process  # noqa: F401 - what every agent imports, paid once here
    import supervisor.cli  # noqa: F401
    import supervisor.scenario.fleet_config  # noqa: F401

    if (n := _threads()) != 1:
        _send(sock, {"error": f"fork server: {n} threads after its imports (a fork copies only the "
                              "calling one; OPENBLAS_NUM_THREADS=1 keeps numpy to one)"})
        return 2
    gc.freeze()  # the imports' objects stay out of the children's collections: fewer copied pages
    _send(sock, {"ready": os.getpid()})
    while True:
        _reap(sock)
        if not select.select([sock], [], [], REAP_EVERY_S)[0]:
            continue
        data, fds, _, _ = socket.recv_fds(sock, MAX_MESSAGE, 2)
        if not data:  # the launcher is gone or done: its agents stay until they exit by themselves
            break
        argv = json.loads(data)["argv"]
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            _child(sock, argv, *fds)
        for f in fds:
            os.close(f)
        _send(sock, {"pid": pid})
    _reap(sock, block=True)
    return 0


class Forked:
    """A forked agent as the launcher sees it: what it uses of subprocess.Popen."""

    def __init__(self, pid: int, stdout, stderr, server: ForkServer):
        self.pid, self.stdout, self.stderr, self._server = pid, stdout, stderr, server

    @property
    def returncode(self) -> int | None:
        return self._server.codes.get(self.pid)

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        with self._server.done:
            if not self._server.done.wait_for(lambda: self.returncode is not None, timeout):
                raise subprocess.TimeoutExpired(f"agent pid {self.pid}", timeout)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:  # not reaped yet: the pid is still this child's
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkServer:
    """The launcher's side: starts the server (env: the children's environment) and forks through it."""

    def __init__(self, env: dict[str, str]):
        self.sock, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.proc = subprocess.Popen([sys.executable, "-m", "supervisor.launch.forkserver", str(theirs.fileno())],
                                     pass_fds=[theirs.fileno()], stdout=subprocess.DEVNULL, env=env)
        theirs.close()
        hello = self._receive()
        if "ready" not in hello:
            self.sock.close()
            self.proc.wait()
            raise RuntimeError(hello.get("error", f"fork server: unexpected {hello}"))
        # Under ``done``: every child's pid in spawn order, and its exit code once reaped (it may be
        # told before spawn() has returned the child).
        self.done = threading.Condition()
        self.spawned: list[int] = []
        self.codes: dict[int, int] = {}
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.lock = threading.Lock()  # one spawn at a time: its pid answer is the next "pid" message

    def _receive(self) -> dict:
        data = self.sock.recv(MAX_MESSAGE)
        return json.loads(data) if data else {"error": "fork server: exited before answering"}

    def _read(self) -> None:
        """Pid answers to spawn(), exit codes to the children."""
        while "error" not in (m := self._receive()):
            with self.done:
                if "pid" in m:
                    self.spawned.append(m["pid"])
                else:
                    self.codes[m["exit"]] = m["code"]
                self.done.notify_all()
        with self.done:  # the server is gone: nobody can reap what is left, said once per child
            for pid in self.spawned:
                if pid not in self.codes:
                    sys.stderr.write(f"dnmpc up: fork server lost; agent pid {pid}'s exit code unknown\n")
                    self.codes[pid] = 1
            self.done.notify_all()

    def spawn(self, argv: list[str]) -> Forked:
        """A child running `dnmpc` with ``argv`` (e.g. ["agent", scenario, "--id", "1", ...])."""
        with self.lock:
            with self.done:
                n = len(self.spawned)  # before asking: the answer may come before we wait for it
            out_r, out_w = os.pipe()
            err_r, err_w = os.pipe()
            socket.send_fds(self.sock, [json.dumps({"argv": argv}).encode()], [out_w, err_w])
            os.close(out_w)
            os.close(err_w)
            with self.done:
                self.done.wait_for(lambda: len(self.spawned) > n or not self.reader.is_alive())
                if len(self.spawned) == n:
                    raise RuntimeError("fork server: exited while starting an agent")
                return Forked(self.spawned[n], open(out_r), open(err_r), self)

    def close(self) -> None:
        """No more agents: the server exits once its children have (the launcher waited for them)."""
        self.sock.shutdown(socket.SHUT_WR)  # the server reads the end; our reader the server's exit
        try:
            self.proc.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            sys.stderr.write(f"dnmpc up: fork server (pid {self.proc.pid}) still waiting for agents after "
                             f"{STOP_S:.0f} s; killed\n")
            self.proc.kill()
            self.proc.wait()
        self.reader.join(timeout=STOP_S)
        self.sock.close()


if __name__ == "__main__":
    sys.exit(serve(int(sys.argv[1])))
