"""`zuav up` from a regular install, and a pymavlink ground station that hears vehicle 1's PX4 heartbeat
and sees its mode. Started by .ci/installed-check with the installed venv's python; stops what it
started by its process group."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    zuav, where = sys.argv[1], Path(sys.argv[2])
    gcs, api, router = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    scn = where / "live.toml"
    scn.write_text(f'name = "ci-installed-{os.getpid()}"\nduration_s = 600.0\nseed = 1\n'
                   f"[mavlink]\napi_port = {api}\ngcs_port = {gcs}\ntcp_port = 0\n"
                   "[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\ntakeoff_time_s = 1e12\n")
    log = open(where / "up.log", "w")
    p = subprocess.Popen([zuav, "up", str(scn), "--listen", f"tcp/127.0.0.1:{router}", "--no-record"],
                         stdout=log, stderr=subprocess.STDOUT, start_new_session=True, cwd=where)
    ok = False
    try:
        c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255, source_component=190)
        hb = c.wait_heartbeat(timeout=120)
        if hb is not None and hb.get_srcSystem() == 1 and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:
            print(f"installed-check: heartbeat from vehicle 1 (PX4, base mode {hb.base_mode}, custom mode "
                  f"{hb.custom_mode:#x})")
            ok = True
        else:
            print(f"installed-check: no PX4 heartbeat within 120 s (got {hb})")
        c.close()
    finally:
        try:
            os.killpg(p.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            rc = p.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            rc = p.wait()
        log.close()
    if not ok or rc != 0:
        print(f"installed-check: zuav up exited {rc}\n" + (where / "up.log").read_text()[-4000:])
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
