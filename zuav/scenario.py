"""Scenario files (TOML): what to simulate, validated with a clear message naming file and field."""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal

import msgspec

from zuav.models.effects import FAULT_DIMS
from zuav.models.wind import TURBULENCE_W20_M_S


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


class Emitter(msgspec.Struct, forbid_unknown_fields=True):
    """An emitter switched on by time (``[[emitters]]``): an RF jammer or GNSS spoofer, a sound source,
    a laser or a projected ground pattern. Its agent publishes on ``air/<medium>/<id>``."""

    id: str
    medium: Literal["rf", "acoustic", "optical"]
    kind: Literal["noise_jammer", "gnss_spoofer", "tone", "laser", "pattern"]
    pos: list[float]  # ENU m
    start_s: float = 0.0
    stop_s: float = 1e12
    eirp_dbm: float = -1e9  # rf
    center_hz: float = 1575.42e6  # rf, GPS L1
    bandwidth_hz: float = 2.046e6  # rf
    spoof_pos_offset_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    spoof_vel_offset_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    spl_1m_db: float = -1e9  # acoustic
    freq_hz: float = 0.0  # acoustic
    power_w: float = 0.0  # laser
    divergence_rad: float = 1e-3  # laser
    pattern_vel_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])  # pattern
    radius_m: float = 0.0  # pattern


class Fault(msgspec.Struct, forbid_unknown_fields=True):
    """A sensor fault of one vehicle during ``[start_s, stop_s)`` (``[[faults]]``)."""

    vehicle: int
    sensor: Literal["imu", "gnss", "baro", "mag", "range", "flow"]
    mode: Literal["off", "stuck", "offset", "noise", "delay", "intermittent"]
    start_s: float = 0.0
    stop_s: float = 1e12
    value: list[float] = msgspec.field(default_factory=lambda: [0.0])  # offset or noise sigma, per component
    delay_samples: int = 0
    drop_probability: float = 0.0


def turbulence_w20(scn: "Scenario") -> float:
    t = scn.turbulence
    return TURBULENCE_W20_M_S[t] if isinstance(t, str) else float(t)


class Scenario(msgspec.Struct, forbid_unknown_fields=True):
    name: str
    duration_s: float
    vehicles: list[Vehicle]
    seed: int = 0
    origin: Origin = msgspec.field(default_factory=Origin)
    timing: Timing = msgspec.field(default_factory=Timing)
    sensors: Sensors = msgspec.field(default_factory=Sensors)
    wind: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Dryden turbulence intensity: a name (none, light, moderate, severe: W20 = 0, 15, 30, 45 kt) or
    # W20 itself, the wind speed at 20 ft in m/s (zuav.models.wind)
    turbulence: str | float = "none"
    emitters: list[Emitter] = []
    faults: list[Fault] = []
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
    if isinstance(scn.turbulence, str) and scn.turbulence not in TURBULENCE_W20_M_S:
        fail("turbulence", f"{scn.turbulence!r}: expected one of {', '.join(TURBULENCE_W20_M_S)} or W20 in m/s")
    if not isinstance(scn.turbulence, str) and not 0.0 <= scn.turbulence <= 40.0:
        fail("turbulence", f"W20 = {scn.turbulence} m/s must be in [0, 40]")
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
    _check_attacks(scn, fail)


def _check_attacks(scn: Scenario, fail) -> None:
    names: set[str] = set()
    for i, e in enumerate(scn.emitters):
        here = f"emitters[{i}]"
        if not _NAME.match(e.id):
            fail(f"{here}.id", f"{e.id!r} must use only letters, digits, '_' and '-' (it becomes a bus key)")
        if e.id in names:
            fail(f"{here}.id", f"duplicate emitter id {e.id!r}")
        names.add(e.id)
        kinds = {"rf": ("noise_jammer", "gnss_spoofer"), "acoustic": ("tone",), "optical": ("laser", "pattern")}
        if e.kind not in kinds[e.medium]:
            fail(f"{here}.kind", f"{e.kind!r} is not a {e.medium} emitter; expected one of {', '.join(kinds[e.medium])}")
        for fld in ("pos", "spoof_pos_offset_enu", "spoof_vel_offset_enu", "pattern_vel_enu"):
            if len(getattr(e, fld)) != 3:
                fail(f"{here}.{fld}", f"expected [east, north, up], got {len(getattr(e, fld))} values")
        if not e.stop_s > e.start_s:
            fail(f"{here}.stop_s", f"must be after start_s = {e.start_s}")
    ids = {v.id for v in scn.vehicles}
    for i, f in enumerate(scn.faults):
        here = f"faults[{i}]"
        if f.vehicle not in ids:
            fail(f"{here}.vehicle", f"no vehicle with id {f.vehicle}")
        if len(f.value) not in (1, FAULT_DIMS[f.sensor]):
            fail(f"{here}.value", f"expected 1 or {FAULT_DIMS[f.sensor]} values for {f.sensor}, got {len(f.value)}")
        if not 0.0 <= f.drop_probability <= 1.0:
            fail(f"{here}.drop_probability", f"must be in [0, 1], got {f.drop_probability}")
        if not 0 <= f.delay_samples <= 64:
            fail(f"{here}.delay_samples", f"must be in 0..64, got {f.delay_samples}")
        if not f.stop_s > f.start_s:
            fail(f"{here}.stop_s", f"must be after start_s = {f.start_s}")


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
