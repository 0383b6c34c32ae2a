"""Real processes for tests: each in its own process group, all torn down even when a test fails."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid

from zuav.bus.session import free_tcp_port, wait_for_tcp


class Proc:
    def __init__(self, name: str, args: list[str], prefix: list[str] | None = None) -> None:
        self.name = name
        self.lines: list[str] = []
        self.p = subprocess.Popen([*(prefix or []), sys.executable, "-m", "zuav.cli", *args], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                                  start_new_session=True, env=os.environ | {"PYTHONUNBUFFERED": "1"})
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def wait(self, timeout: float) -> int:
        rc = self.p.wait(timeout)
        self._t.join(5)
        return rc

    def signal(self, sig: int) -> None:
        try:
            os.killpg(self.p.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, timeout: float = 20.0) -> int:
        if self.p.poll() is None:
            self.signal(signal.SIGTERM)
        return self.wait(timeout)

    def wait_for_line(self, text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return True
            if self.p.poll() is not None:
                break
            time.sleep(0.05)
        return any(text in line for line in self.lines)


class Procs:
    def __init__(self) -> None:
        self.all: list[Proc] = []

    def start(self, name: str, *args: str, netns: str | None = None) -> Proc:
        p = Proc(name, list(args), ["ip", "netns", "exec", netns] if netns else None)
        self.all.append(p)
        return p

    def router(self, *extra: str) -> tuple[Proc, str]:
        port = free_tcp_port()
        ep = f"tcp/127.0.0.1:{port}"
        p = self.start(f"router:{port}", "router", "--listen", ep, *extra)
        assert wait_for_tcp("127.0.0.1", port, 15), f"router did not listen on {ep}: {p.output}"
        return p, ep

    def cleanup(self) -> None:
        for p in self.all:
            if p.p.poll() is None:
                p.signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        for p in self.all:
            try:
                p.p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.signal(signal.SIGKILL)
                p.p.wait()


def unique_world(prefix: str) -> str:
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


def small_scenario(path, world: str, vehicles: int = 2, duration: float = 12.0) -> str:
    text = f'name = "{world}"\nduration_s = {duration}\nseed = 7\n'
    for i in range(1, vehicles + 1):
        x = 5.0 * i
        text += (f"[[vehicles]]\nid = {i}\nstart = [{x}, 0.0, 0.0]\ntakeoff_time_s = 1.0\n"
                 f"mission = [[{x}, 6.0, 5.0], [{x + 4}, 6.0, 5.0]]\nmission_end = \"hold\"\n")
    path.write_text(text)
    return str(path)


def _start_time(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[19]
    except OSError:
        return None


def _children(pid: int) -> list[int]:
    out = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def _cmdline(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return None


class ProcessTree:
    """Every process a test's orchestrator started, by pid (with its start time, so a reused pid is
    never mistaken for ours), watched from the outside while it runs. Nothing is found by pattern."""

    def __init__(self, root: int) -> None:
        self.root = root
        self.seen: dict[int, tuple[str, str]] = {}  # pid -> (start time, command line)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._watch, daemon=True)
        self._t.start()

    def _watch(self) -> None:
        while not self._stop.is_set():
            self.scan()
            self._stop.wait(0.1)

    def scan(self) -> None:
        todo = [self.root]
        while todo:
            pid = todo.pop()
            for c in _children(pid):
                st = _start_time(c)
                if st is None:
                    continue
                # re-read the command line every time: a child caught between fork and exec still
                # shows its parent's
                cmd = _cmdline(c)
                if cmd is not None and (c not in self.seen or self.seen[c][0] == st):
                    self.seen[c] = (st, cmd)
                todo.append(c)

    def find(self, text: str) -> list[int]:
        """Our processes whose command line contains text."""
        self.scan()
        return [pid for pid, (_, cmd) in list(self.seen.items()) if text in cmd and self._alive(pid)]

    def _alive(self, pid: int) -> bool:
        st = _start_time(pid)
        if st is None or st != self.seen[pid][0]:
            return False
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    def alive(self) -> list[str]:
        """Command lines of the processes of this tree still running."""
        return [self.seen[pid][1] for pid in list(self.seen) if self._alive(pid)]

    def reap(self) -> list[str]:
        """Stop watching; SIGKILL whatever of ours is still running (by pid); return what was."""
        self._stop.set()
        self._t.join(2)
        left = []
        for pid in list(self.seen):
            if self._alive(pid):
                left.append(self.seen[pid][1])
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        return left


def wait_for_sim_time(ep: str, world: str, t_min: float, timeout: float = 60.0) -> float:
    """Block until the world's clock reports a simulation time of at least t_min (its status key);
    returns the time seen. A condition to wait on instead of a wall-clock sleep."""
    from zuav.bus import codec, keys
    from zuav.bus import messages as m
    from zuav.bus.session import open_session

    seen = [0.0]
    done = threading.Event()

    def on_status(sample) -> None:
        try:
            st = codec.decode(sample.payload.to_bytes(), m.ClockStatus)
        except codec.DecodeError:
            return
        seen[0] = max(seen[0], st.t)
        if st.t >= t_min:
            done.set()

    session = open_session([ep])
    try:
        sub = session.declare_subscriber(keys.clock_status(world), on_status)
        done.wait(timeout)
        sub.undeclare()
    finally:
        session.close()
    assert seen[0] >= t_min, f"the clock of {world} reached only t={seen[0]:.2f} s in {timeout:.0f} s"
    return seen[0]
