"""Child processes of `zuav run` / `zuav up`: started in their own sessions, output prefixed, always reaped."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time


from zuav.runtime.agentproc import ORCHESTRATOR_ENV  # a child knows its orchestrator by this, and stops without it
from zuav.runtime.zygote import PR_SET_PDEATHSIG, prctl

def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies, even by SIGKILL (Linux prctl
    PR_SET_PDEATHSIG; it fires when the *thread* that forked exits, so the orchestrator starts children
    from its main thread; the child's own parent watch covers the rest)."""
    if sys.platform.startswith("linux"):
        prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class Supervisor:
    def __init__(self, out=None, on_line=None, zygote=None) -> None:
        self.out = out or sys.stdout
        self.on_line = on_line  # (name, line) -> bool: True if the line was consumed
        self.zygote = zygote  # zuav.runtime.zygote.Zygote: agents are forked from it (None: started by command)
        self.procs: dict[str, subprocess.Popen] = {}
        self._lock = threading.Lock()
        self._status = ""
        self.tty = hasattr(self.out, "isatty") and self.out.isatty()

    def start(self, name: str, command: list[str], agent=None) -> subprocess.Popen:
        """Start one agent process from its command (zuav.runtime.agentproc.AgentSpec.command()); with
        agent, its AgentSpec, and a zygote, fork it from the zygote instead (the same program)."""
        env = os.environ | {"PYTHONUNBUFFERED": "1", ORCHESTRATOR_ENV: str(os.getpid())}
        p = None
        if agent is not None and self.zygote is not None:
            try:
                p = self.zygote.spawn(agent.kind, agent.argv(), command, dict(env))
            except OSError as e:  # the zygote is gone or could not fork: the command starts the same program
                self.say(f"[zuav] {name}: could not fork it ({e}); starting it and the rest from their commands")
                self.zygote = None
        if p is None:
            p = subprocess.Popen(command, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                 text=True, bufsize=1, env=env, preexec_fn=_die_with_parent)
        self.procs[name] = p
        threading.Thread(target=self._pump, args=(name, p), daemon=True).start()
        return p

    def _pump(self, name: str, p: subprocess.Popen) -> None:
        for line in p.stdout:
            line = line.rstrip("\n")
            if self.on_line is not None and self.on_line(name, line):
                continue
            self.say(f"[{name}] {line}")

    def say(self, text: str) -> None:
        with self._lock:
            if self.tty and self._status:
                self.out.write("\r\033[K")
            self.out.write(text + "\n")
            if self.tty and self._status:
                self.out.write(self._status)
            self.out.flush()

    def status(self, text: str) -> None:
        """The live progress line (terminals only)."""
        if not self.tty:
            return
        with self._lock:
            self._status = text
            self.out.write("\r\033[K" + text)
            self.out.flush()

    def clear_status(self) -> None:
        if self.tty and self._status:
            with self._lock:
                self.out.write("\r\033[K")
                self.out.flush()
                self._status = ""

    def exited(self) -> dict[str, int]:
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self, name: str, timeout_s: float = 10.0) -> int | None:
        return self.stop_group([name], timeout_s)[name]

    def stop_group(self, names: list[str], timeout_s: float = 10.0) -> dict[str, int | None]:
        """SIGTERM every process of the group at once, then wait for each (up to timeout_s in all; one
        that has not stopped by then is killed). A group's processes do not depend on each other."""
        for name in names:
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        codes: dict[str, int | None] = {}
        for name in names:
            p = self.procs.get(name)
            if p is None:
                codes[name] = None
                continue
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f"[{name}] did not stop within {timeout_s:.0f} s; killing it")
                self._kill(p)
            codes[name] = p.returncode
        return codes

    def _kill(self, p: subprocess.Popen) -> None:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait()

    def stop_all(self, order: list | None = None, timeout_s: float = 10.0) -> dict[str, int | None]:
        """Stop in order; an entry of the order is a name or a list of names stopped together."""
        groups = [[g] if isinstance(g, str) else list(g) for g in (order or [])]
        listed = {n for g in groups for n in g}
        groups += [[n] for n in self.procs if n not in listed]
        codes = {}
        for g in groups:
            codes.update(self.stop_group(g, timeout_s))
        for p in self.procs.values():  # anything left over (its process group too)
            if p.poll() is None:
                self._kill(p)
        return codes


def describe_exit(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"
