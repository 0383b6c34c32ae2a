"""The bus contract in one table: every key pattern, what it carries and who produces it.

A row's ``pattern`` is the key below ``zuav/<world>/`` with ``*`` for one chunk (an id) and ``**``
for the rest. ``type`` is the message type (JSON with its JSON Schema) or None for raw frames with a
wire format of their own (``raw`` names it). The codec's type check (:func:`row_for`), the recorder's
channel encodings and ``zuav echo`` all derive from this table; a new key is one row here and a
builder in :mod:`zuav.bus.keys`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from zuav.bus import keys
from zuav.bus import messages as m


@dataclass(frozen=True)
class KeyRow:
    pattern: str
    type: type | None
    producer: str  # agent kinds that publish it ("any": the open air, DESIGN.md §2)
    raw: str = ""  # wire format of a raw row: "mavlink2", "astm-f3411", "bytes"
    doc: str = ""


ROWS: tuple[KeyRow, ...] = (
    KeyRow("uav/*/truth", m.UavTruth, "uav", doc="true state (referee)"),
    KeyRow("uav/*/estimate", m.UavEstimate, "uav", doc="the onboard EKF"),
    KeyRow("uav/*/detectors", m.UavDetectors, "uav", doc="the onboard detectors' statistics and thresholds (every step)"),
    KeyRow("uav/*/plan", m.UavPlan, "uav", doc="the motion primitive being flown"),
    KeyRow("uav/*/setpoint", m.UavSetpoint, "uav", doc="the current setpoint and mode"),
    KeyRow("uav/*/summary", m.UavSummary, "uav", doc="end-of-run summary"),
    KeyRow("uav/*/cmd", m.Command, "any", doc="high-level commands"),
    *(KeyRow(f"uav/*/sensor/{kind}", cls, "uav", doc=f"{kind} readings after attacks")
      for kind, cls in m.SENSOR_TYPES.items()),
    KeyRow("uav/*/mavlink/up", None, "ground-link", raw="mavlink2",
           doc="MAVLink 2 frames to the vehicle from its ground station, through the link model"),
    KeyRow("uav/*/mavlink/radio/*", None, "attacker", raw="mavlink2",
           doc="MAVLink 2 frames another transmitter puts on the vehicle's link (one key each)"),
    KeyRow("uav/*/mavlink/down", None, "uav", raw="mavlink2", doc="MAVLink 2 frames from the vehicle"),
    KeyRow("uav/*/mavlink/air", None, "ground-link", raw="mavlink2",
           doc="the ground station's uplink frames as transmitted: what other radios on the band hear"),
    KeyRow("uav/*/foxglove/pose", m.PoseInFrame, "recorder", doc="recording only"),
    KeyRow("uav/*/foxglove/location", m.LocationFix, "recorder", doc="recording only"),
    KeyRow("uav/*/foxglove/scene", m.SceneUpdate, "recorder", doc="recording only"),
    KeyRow("air/*/*/foxglove/scene", m.SceneUpdate, "recorder", doc="recording only: emitters and their reach"),
    KeyRow("air/rf/*", m.RfEmission, "any", doc="RF emitters: jammers, spoofers"),
    KeyRow("air/acoustic/*", m.AcousticEmission, "any", doc="sound sources"),
    KeyRow("air/optical/*", m.OpticalEmission, "any", doc="lasers and projected patterns"),
    KeyRow("air/magnetic/*", m.MagneticEmission, "any", doc="coils: magnetometer spoofers"),
    KeyRow("attack/*/control", m.AttackControl, "any", doc="switch an attacker on or off (user-controlled activation)"),
    KeyRow("air/rid/*", m.RidBroadcast, "any", doc="Remote ID broadcasts: F3411 messages or packs, with the physical layer"),
    KeyRow("rid/*/track", m.RidTrack, "rid-observer", doc="an observer's tracks of the UAS it hears"),
    KeyRow("rid/*/summary", m.RidObserverSummary, "rid-observer", doc="an observer's end-of-run reconstruction"),
    KeyRow("net/*/*", m.NetState, "uav", doc="inter-UAV broadcasts (net/<from>/all): what each receiver hears is "
                                             "decided by the channel model (zuav.models.swarm)"),
    KeyRow("event/**", m.Event, "any", doc="events"),
    KeyRow("clock/tick", m.StepRequest, "clock", doc="real-time ticks"),
    KeyRow("clock/status", m.ClockStatus, "clock", doc="progress (not recorded)"),
    KeyRow("step/*/*", m.StepRequest, "clock", doc="queryable: advance this agent one step"),
    KeyRow("alive/*/*", None, "any", raw="liveliness", doc="liveliness token"),
    KeyRow("state/*/*", m.AgentState, "any", doc="queryable: the agent's own state (zuav status)"),
)


def _matches(pattern: tuple[str, ...], chunks: tuple[str, ...]) -> bool:
    for i, p in enumerate(pattern):
        if p == "**":
            return len(chunks) > i
        if i >= len(chunks) or (p != "*" and p != chunks[i]):
            return False
    return len(chunks) == len(pattern)


_SPLIT = tuple((tuple(r.pattern.split("/")), r) for r in ROWS)


@lru_cache(maxsize=4096)
def row_for(key: str) -> KeyRow | None:
    """The contract row of a concrete key (``zuav/<w>/...``), or None for keys outside the contract."""
    info = keys.parse(key)
    if info is None:
        return None
    chunks = (info.section, *info.rest)
    for pattern, row in _SPLIT:
        if _matches(pattern, chunks):
            return row
    return None


def type_for(key: str) -> type | None:
    row = row_for(key)
    return row.type if row is not None else None


def table_markdown() -> str:
    """The table as docs/architecture.md shows it."""
    lines = ["| key below `zuav/<w>/` | payload | producer | what |", "|---|---|---|---|"]
    for r in ROWS:
        payload = m.schema_name(r.type) if r.type is not None else f"raw ({r.raw})"
        lines.append(f"| `{r.pattern}` | {payload} | {r.producer} | {r.doc} |")
    return "\n".join(lines)
