"""Foxglove messages derived from bus samples: what a recording (zuav.recording.writer) and the live view
(zuav.live) add to the bus's own channels so a world opens in Foxglove with something to look at. One
:class:`Derivations` per recording or view; ``derive(key, msg, t_ns)`` returns the (topic, message)
pairs a sample gives, so a recording and the live view show the same.

Per vehicle ``uav/<id>/foxglove/...``:

* ``pose``, ``location``, ``scene`` (from ``truth``): the true pose (``foxglove.PoseInFrame``, frame
  "world", ENU), the true WGS84 fix (``foxglove.LocationFix``), the body, heading arrow and label;
* ``estimate_pose`` and ``estimate_location`` (from ``estimate``): where the vehicle believes it is;
* ``gnss_location`` (from ``sensor/gnss``): the fix as the receiver reports it, spoofed or not;
* ``path`` (from ``truth``, at most once a second): the path flown, a line of positions 0.5 s apart;
* ``plan`` (from ``plan``): the leg being flown, its motion primitive drawn as a line.

Per emitter ``air/<medium>/<id>/foxglove/scene``: a cube where it is and a translucent sphere of the
distance at which it acts. Per Remote ID observer ``rid/<observer>/foxglove/tracks``: each track it keeps,
a track its checks flagged (a ghost, they say) drawn red. Every ``event/<agent>`` is also a ``foxglove.Log`` on ``foxglove/log/<agent>``.
"""

from __future__ import annotations

import math

import numpy as np

from zuav.bus import keys
from zuav.bus import messages as m
from zuav.models.propagation import ATMOSPHERE, Atmosphere, effect_radius_m

PATH_SPACING_S = 0.5  # [D] a flown path's points, this far apart in time
PATH_PERIOD_S = 1.0  # [D] the path entity is redrawn this often
PATH_POINTS = 1200  # [D] the last 10 minutes at PATH_SPACING_S
PLAN_POINTS = 20  # [D] points along a drawn leg

_BODY = m.Color(r=0.2, g=0.5, b=0.9, a=0.9)
_HEADING = m.Color(r=1.0, g=0.4, b=0.1, a=1.0)
_LABEL = m.Color(r=1.0, g=1.0, b=1.0, a=1.0)
_PATH = m.Color(r=0.3, g=0.8, b=1.0, a=0.8)
_PLAN = m.Color(r=1.0, g=1.0, b=0.3, a=0.8)
_TRACK = m.Color(r=0.2, g=1.0, b=0.4, a=1.0)
_GHOST = m.Color(r=1.0, g=0.1, b=0.1, a=1.0)
_EMITTER_COLORS = {"noise_jammer": m.Color(r=0.9, g=0.1, b=0.1, a=1.0), "gnss_spoofer": m.Color(r=1.0, g=0.6, b=0.0, a=1.0),
                   "tone": m.Color(r=0.6, g=0.2, b=0.9, a=1.0), "laser": m.Color(r=0.1, g=0.9, b=0.2, a=1.0),
                   "pattern": m.Color(r=0.1, g=0.9, b=0.2, a=1.0)}
_IDENTITY = m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
# foxglove.Log levels (Foxglove's LogLevel): what an event's kind says about it
_WARN_KINDS = ("failsafe", "saturated", "leg_timeout", "alarm", "command_rejected", "rejected", "attack_start",
               "link_attack", "data_link")
_ERROR_KINDS = ("crashed", "collision", "ground_impact", "agent_lost", "dropped")


def quat(roll: float, pitch: float, yaw: float) -> m.Quaternion:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return m.Quaternion(w=cr * cp * cy + sr * sp * sy, x=sr * cp * cy - cr * sp * sy,
                        y=cr * sp * cy + sr * cp * sy, z=cr * cp * sy - sr * sp * cy)


def stamp(t_ns: int) -> m.Time:
    return m.Time(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _at(p) -> m.Pose:
    return m.Pose(position=m.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=_IDENTITY)


def _fix(t_ns: int, lat: float, lon: float, alt: float, sigma_h: float | None = None,
         sigma_v: float | None = None) -> m.LocationFix:
    if sigma_h is None:
        cov, kind = [0.0] * 9, 0
    else:  # DIAGONAL_KNOWN: east, north, up variances
        h, v = float(sigma_h) ** 2, float(sigma_v if sigma_v is not None else sigma_h) ** 2
        cov, kind = [h, 0.0, 0.0, 0.0, h, 0.0, 0.0, 0.0, v], 2
    return m.LocationFix(timestamp=stamp(t_ns), frame_id="world", latitude=float(lat), longitude=float(lon),
                         altitude=float(alt), position_covariance=cov, position_covariance_type=kind)


def _line(points, color: m.Color, thickness: float = 0.08) -> m.LinePrimitive:
    return m.LinePrimitive(type=0, pose=_at((0.0, 0.0, 0.0)), thickness=thickness, scale_invariant=False,
                           points=[m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points],
                           color=color, colors=[], indices=[])


def _entity(t_ns: int, ident: str, **parts) -> m.SceneEntity:
    kw = dict(arrows=[], cubes=[], metadata=[])
    kw.update(parts)
    return m.SceneEntity(timestamp=stamp(t_ns), frame_id="world", id=ident, lifetime=m.Duration(sec=0, nsec=0),
                         frame_locked=False, **kw)


def scenario_context(scenario_text: str | None) -> tuple[Atmosphere, object | None, str, str]:
    """The scenario's air (how far its sound sources reach), its geodetic origin and its GNSS receiver class
    and capture rule (how far its jammers and spoofers reach), from its TOML text (the recording's attachment, the live view's file); ISO's
    reference air, no origin and the textbook receiver if it cannot be read (the scenario was checked where it
    was loaded)."""
    import tomllib

    from zuav.models.frames import GeodeticOrigin

    atmosphere, origin, receiver, capture = ATMOSPHERE, None, "textbook", "minimum-power"
    if not scenario_text:
        return atmosphere, origin, receiver, capture
    try:
        doc = tomllib.loads(scenario_text)
        a = doc.get("atmosphere", {})
        atmosphere = Atmosphere(float(a.get("temperature_c", 20.0)), float(a.get("humidity_pct", 50.0)),
                                float(a.get("pressure_kpa", 101.325)), bool(a.get("sound_absorption", True)))
        from zuav.scenario import Origin

        o = doc.get("origin", {})
        d = Origin()
        origin = GeodeticOrigin(float(o.get("lat_deg", d.lat_deg)), float(o.get("lon_deg", d.lon_deg)),
                                float(o.get("alt_m", d.alt_m)))
        from zuav.models.sensors.gnss import RECEIVER_CLASSES

        named = doc.get("sensors", {}).get("gnss_receiver", receiver)
        receiver = named if named in RECEIVER_CLASSES else receiver
        rule = doc.get("sensors", {}).get("gnss_capture", capture)
        capture = rule if rule in ("minimum-power", "per-satellite") else capture
    except (tomllib.TOMLDecodeError, TypeError, ValueError, AttributeError, ImportError):
        pass
    return atmosphere, origin, receiver, capture


class Derivations:
    """The Foxglove messages a stream of bus samples gives (stateful: emitters are drawn when they change,
    a path accumulates)."""

    def __init__(self, atmosphere: Atmosphere = ATMOSPHERE, origin=None, receiver: str = "textbook",
                 capture: str = "minimum-power", *, redraw_s: float | None = None) -> None:
        self.capture = capture  # the scenario's GNSS capture rule: where its spoofers take the solution
        self.atmosphere = atmosphere
        self.receiver = receiver  # the scenario's GNSS receiver class: where its jammers take the fix
        # what is drawn only when it changes (an emitter) is drawn again this often too: a live viewer that
        # connects later sees it (None: on change only, as a recording, read from its start, needs)
        self.redraw_s = redraw_s
        self._drawn_t: dict[str, float] = {}
        self.origin = origin  # zuav.models.frames.GeodeticOrigin: an estimate's WGS84 fix (None: not drawn)
        self._drawn: dict[str, tuple] = {}
        self._path: dict[str, list] = {}  # vehicle key -> [(t, pos)], PATH_SPACING_S apart
        self._path_sent: dict[str, float] = {}

    def derive(self, key: str, msg, t_ns: int) -> list[tuple[str, object]]:
        info = keys.parse(key)
        if info is None:
            return []
        if isinstance(msg, m.UavTruth):
            return self._truth(info.world, msg, t_ns)
        if isinstance(msg, m.UavEstimate):
            return self._estimate(info.world, msg, t_ns)
        if isinstance(msg, m.GnssSample):
            return [(keys.foxglove(info.world, msg.id, "gnss_location"),
                     _fix(t_ns, msg.lat_deg, msg.lon_deg, msg.alt_m, msg.eph_m, msg.epv_m))]
        if isinstance(msg, m.UavPlan):
            return self._plan(info.world, msg, t_ns)
        if isinstance(msg, (m.RfEmission, m.AcousticEmission, m.OpticalEmission, m.MagneticEmission)):
            return self._emitter(key, info.world, msg, t_ns)
        if isinstance(msg, m.RidTrack):
            return self._rid_track(info.world, msg, t_ns)
        if isinstance(msg, m.Event):
            # one channel per source (foxglove/log/<agent>): a channel's order is then its publisher's, the same
            # in every run (Foxglove's Log panel reads every foxglove.Log topic at once)
            agent = key[len(f"{keys.world(info.world)}/event/"):]
            return [(f"{keys.world(info.world)}/foxglove/log/{agent}", self._log(msg, t_ns))]
        return []

    # -- vehicles -------------------------------------------------------------------------------------
    def _truth(self, world: str, truth: m.UavTruth, t_ns: int) -> list[tuple[str, object]]:
        pose = m.PoseInFrame(timestamp=stamp(t_ns), frame_id="world", pose=m.Pose(
            position=m.Vector3(x=truth.pos_enu[0], y=truth.pos_enu[1], z=truth.pos_enu[2]),
            orientation=quat(*truth.roll_pitch_yaw)))
        above = (truth.pos_enu[0], truth.pos_enu[1], truth.pos_enu[2] + 0.6)
        scene = m.SceneUpdate(entities=[_entity(
            t_ns, f"uav/{truth.id}",
            metadata=[m.KeyValuePair(key="landed", value=str(truth.landed).lower()),
                      m.KeyValuePair(key="crashed", value=str(truth.crashed).lower())],
            cubes=[m.CubePrimitive(pose=pose.pose, size=m.Vector3(x=0.5, y=0.5, z=0.12), color=_BODY)],
            arrows=[m.ArrowPrimitive(pose=pose.pose, shaft_length=0.5, shaft_diameter=0.05, head_length=0.2,
                                     head_diameter=0.12, color=_HEADING)],
            texts=[m.TextPrimitive(pose=_at(above), billboard=True, font_size=14.0, scale_invariant=True, color=_LABEL,
                                   text=f"uav/{truth.id}" + (" (crashed)" if truth.crashed else ""))])])
        out = [(keys.foxglove(world, truth.id, "pose"), pose),
               (keys.foxglove(world, truth.id, "location"), _fix(t_ns, truth.lat_deg, truth.lon_deg, truth.alt_m)),
               (keys.foxglove(world, truth.id, "scene"), scene)]
        t = t_ns * 1e-9
        vk = keys.uav(world, truth.id, "truth")
        path = self._path.setdefault(vk, [])
        if not path or t - path[-1][0] >= PATH_SPACING_S - 1e-9:
            path.append((t, tuple(truth.pos_enu)))
            del path[:-PATH_POINTS]
        if t - self._path_sent.get(vk, -math.inf) >= PATH_PERIOD_S - 1e-9 and len(path) >= 2:
            self._path_sent[vk] = t
            line = _line([p for _, p in path] + [tuple(truth.pos_enu)], _PATH)
            out.append((keys.foxglove(world, truth.id, "path"),
                        m.SceneUpdate(entities=[_entity(t_ns, f"uav/{truth.id}/path", lines=[line])])))
        return out

    def _estimate(self, world: str, e: m.UavEstimate, t_ns: int) -> list[tuple[str, object]]:
        if not e.initialised:
            return []
        out: list[tuple[str, object]] = [(keys.foxglove(world, e.id, "estimate_pose"), m.PoseInFrame(
            timestamp=stamp(t_ns), frame_id="world", pose=m.Pose(
                position=m.Vector3(x=e.pos_enu[0], y=e.pos_enu[1], z=e.pos_enu[2]), orientation=quat(*e.roll_pitch_yaw))))]
        if self.origin is not None:
            lat, lon, alt = (float(np.atleast_1d(x)[0]) for x in self.origin.enu_to_geodetic(np.asarray([e.pos_enu])))
            out.append((keys.foxglove(world, e.id, "estimate_location"),
                        _fix(t_ns, lat, lon, alt, e.pos_sigma_h, e.pos_sigma_v)))
        return out

    def _plan(self, world: str, p: m.UavPlan, t_ns: int) -> list[tuple[str, object]]:
        tau = np.linspace(0.0, max(p.duration, 0.0), PLAN_POINTS)[:, None]
        pts = (np.asarray(p.alpha) / 120 * tau ** 5 + np.asarray(p.beta) / 24 * tau ** 4 + np.asarray(p.gamma) / 6 * tau ** 3
               + np.asarray(p.a0) / 2 * tau ** 2 + np.asarray(p.v0) * tau + np.asarray(p.p0))
        if not np.all(np.isfinite(pts)):
            return []
        target = m.SpherePrimitive(pose=_at(p.target_enu), size=m.Vector3(x=0.4, y=0.4, z=0.4), color=_PLAN)
        return [(keys.foxglove(world, p.id, "plan"), m.SceneUpdate(entities=[_entity(
            t_ns, f"uav/{p.id}/plan", lines=[_line(pts, _PLAN, 0.05)], spheres=[target])]))]

    # -- emitters, observers, events --------------------------------------------------------------------
    def _emitter(self, key: str, world: str, msg, t_ns: int) -> list[tuple[str, object]]:
        """Drawn when it switches or moves, not every step; deleted while it is off."""
        state = (msg.active, tuple(msg.pos_enu))
        t = t_ns * 1e-9
        again = self.redraw_s is not None and msg.active and t - self._drawn_t.get(key, -math.inf) >= self.redraw_s
        if not again and (self._drawn.get(key) == state or (not msg.active and key not in self._drawn)):
            return []
        self._drawn[key] = state
        self._drawn_t[key] = t
        from zuav.runtime.world import emission_from_message

        e = emission_from_message(msg)
        ident = f"emitter/{e.emitter}"
        if msg.active:
            p = _at(e.pos_enu)
            d = 2.0 * effect_radius_m(e, self.atmosphere, self.receiver, self.capture)
            color = _EMITTER_COLORS.get(e.kind, _LABEL)
            reach = m.Color(r=color.r, g=color.g, b=color.b, a=0.15)
            update = m.SceneUpdate(entities=[_entity(
                t_ns, ident, metadata=[m.KeyValuePair(key="kind", value=e.kind),
                                       m.KeyValuePair(key="effect_radius_m", value=f"{d / 2:.1f}")],
                cubes=[m.CubePrimitive(pose=p, size=m.Vector3(x=0.4, y=0.4, z=0.4), color=color)],
                spheres=[m.SpherePrimitive(pose=p, size=m.Vector3(x=d, y=d, z=d), color=reach)] if d > 0 else [],
                texts=[m.TextPrimitive(pose=p, billboard=True, font_size=14.0, scale_invariant=True, color=color,
                                       text=f"{e.emitter} ({e.kind})")])])
        else:
            update = m.SceneUpdate(deletions=[m.SceneEntityDeletion(timestamp=stamp(t_ns), type=0, id=ident)],
                                   entities=[])
        return [(keys.emitter_scene(world, e.medium, e.emitter), update)]

    def _rid_track(self, world: str, tr: m.RidTrack, t_ns: int) -> list[tuple[str, object]]:
        color = _GHOST if tr.flags else _TRACK  # flagged by the observer's checks: a ghost, it says
        p = _at(tr.pos_enu)
        parts = dict(spheres=[m.SpherePrimitive(pose=p, size=m.Vector3(x=0.8, y=0.8, z=0.8), color=color)],
                     texts=[m.TextPrimitive(pose=_at((tr.pos_enu[0], tr.pos_enu[1], tr.pos_enu[2] + 1.0)), billboard=True,
                                            font_size=12.0, scale_invariant=True, color=color,
                                            text=f"{tr.uas_id} ({tr.observer}"
                                                 + (f", flagged: {', '.join(tr.flags)})" if tr.flags else ")"))],
                     metadata=[m.KeyValuePair(key="rssi_dbm", value=f"{tr.rssi_dbm:.1f}")])
        if tr.operator_enu is not None:
            parts["lines"] = [_line([tr.pos_enu, tr.operator_enu], color, 0.03)]
        return [(keys.rid(world, tr.observer, "foxglove/tracks"),
                 m.SceneUpdate(entities=[_entity(t_ns, f"rid/{tr.observer}/{tr.emitter}", **parts)]))]

    @staticmethod
    def _log(ev: m.Event, t_ns: int) -> m.Log:
        level = 4 if any(k in ev.kind for k in _ERROR_KINDS) else 3 if any(k in ev.kind for k in _WARN_KINDS) else 2
        return m.Log(timestamp=stamp(t_ns), level=level, message=f"{ev.kind}: {ev.detail}" if ev.detail else ev.kind,
                     name=ev.source, file="", line=0)
