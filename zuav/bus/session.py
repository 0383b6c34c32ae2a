"""Zenoh sessions and configs: clients of a router by default, multicast scouting off (DESIGN.md §2)."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


class BusError(RuntimeError):
    """The bus could not be reached or configured; the message says which endpoint or file."""


def make_config(mode: str = "client", connect: list[str] | None = None, listen: list[str] | None = None,
                config_file: str | None = None, connect_timeout_s: float = 10.0) -> zenoh.Config:
    """A Zenoh config. A config file, if given, is the base; --connect/--listen endpoints override it."""
    if config_file:
        path = Path(config_file)
        if not path.is_file():
            raise BusError(f"Zenoh config file {config_file} does not exist")
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as e:  # zenoh raises ZError with the parser's message
            raise BusError(f"Zenoh config file {config_file} is invalid: {e}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if mode != "router" and not connect:
            connect = [DEFAULT_ENDPOINT]
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if mode != "router":
        conf.insert_json5("connect/timeout_ms", json.dumps(int(connect_timeout_s * 1000)))
    return conf


def open_session(connect: list[str] | None = None, config_file: str | None = None, mode: str = "client",
                 listen: list[str] | None = None) -> zenoh.Session:
    conf = make_config(mode, connect, listen, config_file)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        where = ", ".join(connect or [DEFAULT_ENDPOINT]) if not config_file else config_file
        raise BusError(f"cannot join the Zenoh bus at {where}: {e} (is `zuav router` running?)") from None


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port the kernel says is free now (bind to 0 and read it back)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def wait_for_tcp(host: str, port: int, timeout_s: float) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False
