"""Agent processes forked from one warm interpreter (the zygote) instead of each starting Python afresh.

An agent started as ``python -m zuav.agents.uav ...`` spends about a second and a half of CPU before its
first step on the 2-core machine [measured, issue #20]: importing numpy, scipy, numba and zenoh, loading
some thirty kernels from numba's cache, and flying the warm-up vehicle (zuav.runtime.warmup). Twenty UAV
processes spend half a minute of CPU that way, the test suite minutes. The orchestrator has done all of
that already when it starts its agents (it warms the kernels first), so it forks a zygote at that moment,
while it is still one thread, and the zygote forks every agent on request: an agent starts in tens of
milliseconds and shares the zygote's pages (the interpreter, numba and its compiled code) until it writes
to them.

A forked agent is the same program its command would start: the same entry point and argument parser
(``zuav.runtime.agentproc.agent_main``), the same environment and working directory, a session and
process group of its own, its output on a pipe the orchestrator reads, and its command line shown as the
command it stands for (``ps``, /proc/<pid>/cmdline: setproctitle). It is the orchestrator's own child: the
zygote forks twice, the middle process exits at once, and the orchestrator, a child subreaper
(PR_SET_CHILD_SUBREAPER), adopts the agent and waits for it as for any child. An agent notices its
orchestrator's death as before (agentproc.stop_event: its parent changes); the zygote dies with the
orchestrator (PR_SET_PDEATHSIG, set from the thread that forked it) or when its socket closes.

Where fork cannot be used safely (not Linux, or the orchestrator already runs threads) or when
``ZUAV_FORK_AGENTS=0`` is set, agents are started from their commands as before.
"""

from __future__ import annotations

import io
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

FORK_ENV = "ZUAV_FORK_AGENTS"  # "0": start every agent from its command (no zygote)
PR_SET_PDEATHSIG = 1  # linux/prctl.h
_PR_SET_CHILD_SUBREAPER = 36  # linux/prctl.h
_MAX_REQUEST = 1 << 20


def prctl(option: int, value: int) -> bool:
    """Linux prctl(option, value); False where it failed or does not exist."""
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl(option, value, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def available() -> bool:
    """Forking agents is possible here and now: Linux, this process is one thread, not switched off."""
    return (sys.platform.startswith("linux") and os.environ.get(FORK_ENV, "1") != "0"
            and threading.active_count() == 1 and hasattr(socket, "send_fds"))


class ForkedAgent:
    """What the supervisor uses of a subprocess.Popen, for an agent the zygote forked (our child)."""

    def __init__(self, pid: int, args: list[str], stdout) -> None:
        self.pid, self.args, self.stdout = pid, args, stdout
        self.returncode: int | None = None
        self._lock = threading.Lock()

    def poll(self) -> int | None:
        with self._lock:
            if self.returncode is None:
                try:
                    pid, status = os.waitpid(self.pid, os.WNOHANG)
                except ChildProcessError:  # reaped elsewhere: nothing more can be known of it
                    self.returncode = 255
                    return self.returncode
                if pid == self.pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
            return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        pause = 0.001
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(pause)
            pause = min(0.02, pause * 2)
        return self.returncode


class Zygote:
    """The orchestrator's end: fork the zygote now (call it while this process is one thread)."""

    def __init__(self, preload: tuple[str, ...] = ()) -> None:
        if not prctl(_PR_SET_CHILD_SUBREAPER, 1):
            raise OSError("this kernel will not make the orchestrator a child subreaper")
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        orchestrator = os.getpid()
        for stream in (sys.stdout, sys.stderr):  # nothing buffered may be written twice
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        pid = os.fork()
        if pid == 0:  # the zygote
            try:
                ours.close()
                _serve(theirs, orchestrator, preload)
            finally:
                os._exit(0)
        theirs.close()
        self.pid, self._sock = pid, ours
        self._lock = threading.Lock()

    def spawn(self, kind: str, argv: list[str], command: list[str], env: dict[str, str]) -> ForkedAgent:
        """Fork one agent of this kind with these arguments (its command: for ps and messages)."""
        r, w = os.pipe()
        try:
            request = json.dumps({"kind": kind, "argv": argv, "command": command, "env": env,
                                  "cwd": os.getcwd()}).encode()
            with self._lock:
                socket.send_fds(self._sock, [request], [w])
                reply = self._sock.recv(4096)
        finally:
            os.close(w)
        if not reply:
            os.close(r)
            raise OSError("the zygote is gone")
        answer = json.loads(reply)
        if "pid" not in answer:
            os.close(r)
            raise OSError(f"the zygote could not fork {kind}: {answer.get('error')}")
        out = io.TextIOWrapper(io.FileIO(r, "r"), encoding="utf-8", errors="replace", newline=None)
        return ForkedAgent(int(answer["pid"]), command, out)

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass
        try:
            os.waitpid(self.pid, 0)  # it leaves when its socket closes
        except ChildProcessError:
            pass


# -- the zygote ---------------------------------------------------------------------------------------
def _serve(sock: socket.socket, orchestrator: int, preload: tuple[str, ...]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the orchestrator, which stops the agents
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != orchestrator:  # it died before the line above
        os._exit(0)
    import importlib

    import zuav.runtime.agentproc  # noqa: F401 - every agent's entry point

    for module in preload:  # each agent kind's module, imported once for all the agents it forks
        try:
            importlib.import_module(module)
        except Exception:  # noqa: BLE001 - the agent that needs it will say why
            pass
    import setproctitle  # noqa: F401 - loaded once, before any fork

    while True:
        try:
            msg, fds, _flags, _addr = socket.recv_fds(sock, _MAX_REQUEST, 4)
        except OSError:
            os._exit(0)
        if not msg:  # the orchestrator closed its end
            os._exit(0)
        try:
            req = json.loads(msg)
            pid = _fork_agent(sock, req, fds, orchestrator)
            reply = {"pid": pid}
        except Exception as e:  # noqa: BLE001 - told to the orchestrator, which says it
            reply = {"error": f"{type(e).__name__}: {e}"}
        finally:
            for fd in fds:
                os.close(fd)
        try:
            sock.send(json.dumps(reply).encode())
        except OSError:
            os._exit(0)


def _fork_agent(sock: socket.socket, req: dict, fds: list[int], orchestrator: int) -> int:
    """Fork twice: the agent's pid, once the middle process has gone and the orchestrator adopted it."""
    if len(fds) != 1:
        raise ValueError("a request carries one output descriptor")
    r, w = os.pipe()
    middle = os.fork()
    if middle == 0:
        try:
            os.close(r)
            middle_pid = os.getpid()
            agent = os.fork()
            if agent == 0:
                os.close(w)
                _become_agent(sock, req, fds[0], orchestrator, middle_pid)  # never returns
            os.write(w, struct.pack("=i", agent))
        finally:
            os._exit(0)
    os.close(w)
    try:
        data = b""
        while len(data) < 4:
            chunk = os.read(r, 4 - len(data))
            if not chunk:
                break
            data += chunk
    finally:
        os.close(r)
        os.waitpid(middle, 0)  # gone: the agent now belongs to the orchestrator (its subreaper)
    if len(data) != 4:
        raise OSError("the agent's fork failed")
    return struct.unpack("=i", data)[0]


def _line_stream(fd: int) -> io.TextIOWrapper:
    return io.TextIOWrapper(io.FileIO(fd, "w", closefd=False), encoding="utf-8", errors="backslashreplace",
                            line_buffering=True, write_through=True)


def _await_adoption(middle: int, orchestrator: int, timeout_s: float = 5.0) -> None:
    """Wait until the orchestrator (a child subreaper) has adopted this agent, once the middle process
    exited; leave at once if something else adopted it: the orchestrator died while this agent was being
    forked, and nobody would stop an agent that started now (its parent watch would notice only after the
    wait, and its shutdown grace after that)."""
    deadline = time.monotonic() + timeout_s
    while (ppid := os.getppid()) != orchestrator:
        if ppid != middle:  # re-parented to init or another subreaper: the orchestrator is gone
            os._exit(0)
        if time.monotonic() >= deadline:
            return
        time.sleep(0.001)


def _become_agent(sock: socket.socket, req: dict, out_fd: int, orchestrator: int, middle: int) -> None:
    code = 1
    try:
        os.setsid()  # its own session and process group, as start_new_session gives a command
        sock.close()
        os.dup2(out_fd, 1)
        os.dup2(out_fd, 2)
        os.close(out_fd)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.close(devnull)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        import setproctitle

        # before the environment changes: setproctitle finds the argument memory from the original environ
        setproctitle.setproctitle(" ".join(req["command"]))
        os.environ.clear()
        os.environ.update(req["env"])
        os.chdir(req["cwd"])
        # its output as PYTHONUNBUFFERED gives a command: every line reaches the orchestrator when written
        sys.stdout, sys.stderr = _line_stream(1), _line_stream(2)
        sys.stdin = open(0, closefd=False)
        _await_adoption(middle, orchestrator)
        from zuav.runtime.agentproc import agent_main

        sys.argv = [req["command"][0], *req["argv"]]
        try:
            code = agent_main(req["kind"], list(req["argv"]))
        except SystemExit as e:  # as the interpreter ends on it: an int is the code, anything else is printed
            if e.code is None or isinstance(e.code, int):
                code = e.code or 0
            else:
                print(e.code, file=sys.stderr)
                code = 1
    except BaseException:  # noqa: BLE001 - as an uncaught exception ends a command: its traceback, exit 1
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code if isinstance(code, int) else 1)
