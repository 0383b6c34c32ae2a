"""Scenario files (TOML): what to simulate, validated with a clear message naming file and field."""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal

import msgspec


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid; the message names the file, the field and the problem."""


class Origin(msgspec.Struct, forbid_unknown_fields=True):
    # default: PX4 SIH's start location (SIH_LOC_LAT0/LON0/H0), Zurich
    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 489.4


class Timing(msgspec.Struct, forbid_unknown_fields=True):
    physics_hz: int = 250  # RK4 step rate, also the IMU and control rate
    autopilot_hz: int = 25  # mode logic rate [D]
    log_hz: int = 10  # time-series rate of the outputs


class Sensors(msgspec.Struct, forbid_unknown_fields=True):
    ideal: bool = False  # the seed's "ideal world": every sensor noise and bias off
    # Earth field at the default origin, NOAA WMM2025 (approximate): declination, inclination, intensity
    mag_declination_deg: float = 3.2
    mag_inclination_deg: float = 63.7
    mag_intensity_ut: float = 48.3


class Vehicle(msgspec.Struct, forbid_unknown_fields=True):
    id: int
    start: list[float]
    yaw_deg: float = 0.0
    takeoff_time_s: float = 3.0
    takeoff_alt_m: float | None = None  # default: the first waypoint's altitude
    mission: list[list[float]] = []
    mission_end: Literal["land", "rtl", "hold"] = "land"


class Scenario(msgspec.Struct, forbid_unknown_fields=True):
    name: str
    duration_s: float
    vehicles: list[Vehicle]
    seed: int = 0
    origin: Origin = msgspec.field(default_factory=Origin)
    timing: Timing = msgspec.field(default_factory=Timing)
    sensors: Sensors = msgspec.field(default_factory=Sensors)
    wind: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    source: str = ""  # where it was loaded from (not a TOML field users set)


_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


def _check(scn: Scenario, where: str) -> None:
    def fail(field: str, msg: str):
        raise ScenarioError(f"{where}: {field}: {msg}")

    if not _NAME.match(scn.name):
        fail("name", f"{scn.name!r} must use only letters, digits, '_' and '-' (it becomes a bus key)")
    if not scn.duration_s > 0:
        fail("duration_s", f"must be positive, got {scn.duration_s}")
    t = scn.timing
    for fld in ("autopilot_hz", "log_hz"):
        rate = getattr(t, fld)
        if rate <= 0 or t.physics_hz % rate:
            fail(f"timing.{fld}", f"{rate} Hz must be positive and divide timing.physics_hz = {t.physics_hz}")
    if t.physics_hz <= 0 or t.physics_hz % 50:
        fail("timing.physics_hz", f"{t.physics_hz} Hz must be a positive multiple of 50 (sensor rates divide it)")
    if len(scn.wind) != 3:
        fail("wind", f"expected [east, north, up] in m/s, got {len(scn.wind)} values")
    if not scn.vehicles:
        fail("vehicles", "a scenario needs at least one [[vehicles]] entry")
    seen: set[int] = set()
    for i, v in enumerate(scn.vehicles):
        here = f"vehicles[{i}]"
        if v.id in seen:
            fail(f"{here}.id", f"duplicate vehicle id {v.id}")
        if v.id < 1 or v.id > 255:
            fail(f"{here}.id", f"{v.id} must be in 1..255 (it is the MAVLink system id)")
        seen.add(v.id)
        if len(v.start) != 3:
            fail(f"{here}.start", f"expected [x, y, z] in metres ENU, got {len(v.start)} values")
        if v.start[2] < 0:
            fail(f"{here}.start", f"z = {v.start[2]} is below the ground (z >= 0)")
        for j, wp in enumerate(v.mission):
            if len(wp) != 3:
                fail(f"{here}.mission[{j}]", f"expected [x, y, z] in metres ENU, got {len(wp)} values")
            if wp[2] <= 0:
                fail(f"{here}.mission[{j}]", f"altitude {wp[2]} m must be above the ground")
        if v.takeoff_alt_m is not None and v.takeoff_alt_m <= 0:
            fail(f"{here}.takeoff_alt_m", "must be above the ground")


def parse_scenario(text: str, where: str = "<string>") -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{where}: not valid TOML: {e}") from None
    raw.pop("source", None)
    try:
        scn = msgspec.convert(raw, Scenario)
    except msgspec.ValidationError as e:
        msg = str(e)
        m = re.search(r" - at `\$\.?(.*)`$", msg)
        field = m.group(1) if m else "(top level)"
        msg = msg[: m.start()] if m else msg
        raise ScenarioError(f"{where}: {field or '(top level)'}: {msg}") from None
    _check(scn, where)
    scn.source = where
    return scn


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read scenario: {e.strerror}") from None
    return parse_scenario(text, str(path))


def demo_scenario_path() -> Path:
    """The packaged copy of scenarios/demo.toml."""
    return Path(str(resources.files("zuav") / "data" / "demo.toml"))
