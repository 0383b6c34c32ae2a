"""A Remote ID observer: receivers in the field that hear broadcasts, decode them and keep a track per
UAS, reconstructing each drone's path and its operator's position from broadcasts alone (the privacy
analysis of the seed paper's use case; Svaigen et al., MobiWac 2022).

Each transmission is heard by each receiver with the RSSI of :func:`zuav.remoteid.broadcast.rssi_dbm`:
the receiver's shadowing at the transmitter's place (a ShadowingField of the observer's, spatially
correlated) and fast fading drawn from a stream of its own (observer, emitter, counter, time), so the
outcome does not depend on arrival order. A frame any receiver hears is decoded; an invalid one is counted and
dropped. Tracks are keyed by the sender's address (the radio's), named by the Basic ID's UAS ID.
The referee's accuracy report compares every reconstructed position with the truth at its time.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from zuav.models.frames import GeodeticOrigin
from zuav.remoteid import codec as c
from zuav.remoteid.broadcast import SENSITIVITY_DBM, ShadowingField, rssi_dbm
from zuav.remoteid.detect import SPEED_OF_LIGHT
from zuav.remoteid.detect import CHECKS, TrackChecks, duplicate_ids


@dataclass
class Track:
    emitter: str
    uas_id: str = ""
    points: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)  # (t, pos ENU, vel ENU)
    operator_enu: np.ndarray | None = None
    best_rssi: float = -np.inf
    errors: list[float] = field(default_factory=list)  # reconstructed vs true position, per point
    checks: TrackChecks | None = None  # is it real? (zuav.remoteid.detect)


class RidObserver:
    def __init__(self, name: str, receivers: list[list[float]], origin: GeodeticOrigin, seed: int,
                 tdoa_sigma_ns: float | None = None) -> None:
        self.name = name
        # receivers with synchronised clocks time each frame's arrival with this noise (None: they do not)
        self.tdoa_sigma_s = None if tdoa_sigma_ns is None else tdoa_sigma_ns * 1e-9
        self.receivers = np.asarray(receivers, float).reshape(-1, 3)
        self.origin = origin
        self.seed = seed
        self.tracks: dict[str, Track] = {}
        self.shadowing = ShadowingField(len(self.receivers), (seed, zlib.crc32(name.encode())))
        self.heard = 0
        self.missed = 0
        self.invalid = 0

    def _enu(self, lat: float, lon: float, alt: float) -> np.ndarray:
        return np.asarray(self.origin.geodetic_to_enu(np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)),
                          float).reshape(3)

    def receive(self, t: float, emitter: str, transport: str, tx_power_dbm: float, tx_pos, counter: int,
                frame: bytes, truth_pos: np.ndarray | None = None) -> Track | None:
        """One transmission; the track it updated, or None when nobody heard it or it was invalid."""
        rng = np.random.default_rng([self.seed, zlib.crc32(self.name.encode()), zlib.crc32(emitter.encode()),
                                     counter, int(round(t * 1000))])
        tx = np.asarray(tx_pos, float)
        rssi = rssi_dbm(tx_power_dbm, tx, self.receivers, rng, self.shadowing.at(tx, self.receivers))
        heard = rssi >= SENSITIVITY_DBM[transport]
        toa = None
        if self.tdoa_sigma_s is not None:  # light time from the sender (the send time is common to all)
            toa = (np.linalg.norm(self.receivers - tx, axis=1) / SPEED_OF_LIGHT
                   + rng.normal(0.0, self.tdoa_sigma_s, len(self.receivers)))
        if not heard.any():
            self.missed += 1
            return None
        self.heard += 1
        try:
            msg = c.decode(frame)
        except c.RidError:
            self.invalid += 1
            return None
        track = self.tracks.setdefault(emitter, Track(emitter, checks=TrackChecks(len(self.receivers))))
        track.checks.frame(t, counter, frame)
        track.best_rssi = max(track.best_rssi, float(rssi.max()))
        for part in msg["Messages"] if msg["MessageType"] == c.PACK else [msg]:
            kind = part["MessageType"]
            if kind == c.BASIC_ID:
                track.uas_id = part["UASID"]
            elif kind == c.SYSTEM:
                track.operator_enu = self._enu(part["OperatorLatitude"], part["OperatorLongitude"],
                                               part["OperatorAltitudeGeo"])
            elif kind == c.LOCATION and part["Latitude"] != 0.0:
                pos = self._enu(part["Latitude"], part["Longitude"], part["AltitudeGeo"])
                d = np.radians(part["Direction"]) if part["Direction"] <= 360 else 0.0
                v = part["SpeedHorizontal"] if part["SpeedHorizontal"] < c.INV_SPEED_H else 0.0
                vu = part["SpeedVertical"] if part["SpeedVertical"] < c.INV_SPEED_V else 0.0
                track.points.append((t, pos, np.array([v * np.sin(d), v * np.cos(d), vu])))
                track.checks.location(t, pos, v, part["TimeStamp"], self.receivers, rssi, heard, transport)
                if toa is not None:
                    track.checks.tdoa(t, pos, self.receivers, toa, heard, self.tdoa_sigma_s)
                if truth_pos is not None:
                    track.errors.append(float(np.linalg.norm(pos - truth_pos)))
        return track

    def check_all(self, t: float) -> None:
        """The checks across tracks (a cloned identity), after a step's transmissions."""
        duplicate_ids(self.tracks, t)

    def detection(self, real: set[str]) -> dict:
        """Ghost tracks flagged, and real ones falsely (the referee knows which senders are real)."""
        ghosts = [tr for em, tr in self.tracks.items() if em not in real]
        reals = [tr for em, tr in self.tracks.items() if em in real]
        flagged = [tr for tr in ghosts if tr.checks.flags]
        delays = [min(tr.checks.flags.values()) - tr.points[0][0] for tr in flagged if tr.points]
        by_check = {name: sum(name in tr.checks.flags for tr in ghosts) for name in CHECKS}
        return {"ghost_tracks": len(ghosts), "ghosts_flagged": len(flagged),
                "detection_rate": round(len(flagged) / len(ghosts), 3) if ghosts else None,
                "mean_time_to_flag_s": round(float(np.mean(delays)), 3) if delays else None,
                "real_tracks": len(reals), "false_alarms": sum(bool(tr.checks.flags) for tr in reals),
                "ghosts_flagged_by": by_check}

    def summary(self, true_operator: dict[str, np.ndarray]) -> list[dict]:
        """Per UAS heard: what was reconstructed and how far from the truth (true_operator: emitter -> its
        operator's true position, the take-off point)."""
        out = []
        for em, tr in sorted(self.tracks.items()):
            op_err = (float(np.linalg.norm(tr.operator_enu - true_operator[em]))
                      if tr.operator_enu is not None and em in true_operator else None)
            out.append({"emitter": em, "uas_id": tr.uas_id, "locations": len(tr.points),
                        "first_s": round(tr.points[0][0], 3) if tr.points else None,
                        "last_s": round(tr.points[-1][0], 3) if tr.points else None,
                        "mean_position_error_m": round(float(np.mean(tr.errors)), 3) if tr.errors else None,
                        "max_position_error_m": round(float(np.max(tr.errors)), 3) if tr.errors else None,
                        "operator_error_m": round(op_err, 3) if op_err is not None else None,
                        "best_rssi_dbm": round(tr.best_rssi, 1), "flags": dict(tr.checks.flags)})
        return out
