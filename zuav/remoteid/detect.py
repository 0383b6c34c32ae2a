"""Checks a Remote ID observer runs on every track: is this a real drone where it says it is?
(../shared/reference/attacks-remoteid.md §6.5; GhostBuster, Keizer et al., IEEE CCNC 2024.)

* ``rssi_geometry``: each receiver's RSSI against the free-space RSSI from the *claimed* position, the
  common offset (the unknown transmit power) removed: for a real drone the per-receiver residuals are
  shadowing only; for a ghost sent from elsewhere they follow the geometry. The receivers' mean
  residuals (over the last RSSI_WINDOW frames) are tested for equality: sum((m_i - m)^2) / s^2 against
  the chi-square quantile with n - 1 degrees of freedom at GEOMETRY_ALPHA, where s is what a mean residual
  strays if the sender is where it claims (:func:`sigma_of_mean_db`: the shadowing is spatially
  correlated, so frames from one place do not average it; the receivers' fields are independent). Needs
  two receivers; more receivers see more geometry.
* ``rssi_range``: the mean residual itself against the transport's typical power (its spread, plus
  RANGE_SIGMAS of the mean's own).
* ``localisation`` (GhostBuster-style): with three or more receivers, the transmitter's position and
  power fitted to the receivers' mean RSSIs (free space, least squares, Gauss-Newton), against the mean
  claimed position over the same frames; flagged beyond LOCALISATION_M_PER_DB times the means' sigma in LOCALISATION_RUN checks in a
  row. The fit is kept: it says where the physical emitter is.
* ``tdoa`` (receivers with synchronised clocks, ``tdoa_sigma_ns``): each receiver's time of arrival less
  the light time from the *claimed* position leaves the unknown send time plus timing noise for a real
  drone; for a ghost sent from elsewhere it follows the geometry. The residuals' spread about their mean,
  sum((r_i - r)^2) / sigma^2, is tested against the chi-square quantile with n - 1 degrees of freedom at
  GEOMETRY_ALPHA, per frame, flagged after TDOA_RUN frames in a row; three receivers at least. Multipath
  (a late reflection taken for the direct ray) is not modelled.
* ``kinematics``: the speed implied by consecutive positions against the speed the drone reports, and a
  speed no small UAS reaches.
* ``timestamp``: the Location timestamp against the time of reception (within the hour).
* ``duplicate_id``: one UAS ID heard from two senders far apart (a cloned identity).
* ``counter``: a sender's message counter (it must change when the content does, F3411) repeating with
  other content, or running backwards: frames replayed or injected under its address.
"""

from __future__ import annotations

import collections
import functools

import numpy as np

from zuav.models.propagation import free_space_path_loss_db
from zuav.remoteid.broadcast import BAND_HZ, FAST_FADING_DB, SHADOWING_CORRELATION_M, SHADOWING_DB, TX_POWER_DBM

CHECKS = ("rssi_geometry", "rssi_range", "localisation", "tdoa", "kinematics", "timestamp", "duplicate_id", "counter")
RSSI_WINDOW = 10  # [D] frames averaged per receiver (shadowing 6 dB -> 1.9 dB)
GEOMETRY_ALPHA = 1e-7  # [D] per check: tracks are checked every second, so false alarms stay rare over hours
POWER_SPREAD_DB = 6.0  # [D] one receiver: a transmitter's power is known to +-6 dB (module settings differ)
RANGE_SIGMAS = 3.2  # [D] ... and its mean residual may stray this many of its own sigmas beyond that
SPEED_MISMATCH_M_S = 5.0  # [D] implied vs reported horizontal speed
MAX_SPEED_M_S = 60.0  # [D] beyond any small UAS (F3411 encodes up to 254 m/s)
TIMESTAMP_S = 2.0  # [D] Location time mark against reception (FAA latency <= 1 s, plus the 0.1 s resolution)
DUPLICATE_M = 200.0  # [D] the same UAS ID from senders this far apart
# [D] fitted transmitter this far from where the frames claim to be, per dB of the mean residuals' sigma: the
#   fit's error grows in proportion to theirs (its 99th percentile was ~170 m with 4 receivers at 200-450 m
#   and 1.9 dB on the means), and 1.5 x 200 m per 1.9 dB flags none of 80 real drones in 20 fields with
#   spatially correlated shadowing (1.0 x flagged 2 and 6 of 80 with 4 and 8 receivers) ...
LOCALISATION_M_PER_DB = 1.5 * 200.0 / 1.9
LOCALISATION_RUN = 5  # [D] ... in this many consecutive checks
TDOA_RUN = 3  # [D] frames in a row whose arrival times the claimed position does not explain
SPEED_OF_LIGHT = 299_792_458.0


@functools.cache
def geometry_limit(n: int) -> float:
    """chi2.ppf(1 - GEOMETRY_ALPHA, n - 1), as scipy.special's chdtri (not scipy.stats: ~0.3 s, ~40 MB), imported
    only by an observer that checks geometry (a UAV process imports this module for its constants)."""
    from scipy.special import chdtri

    return float(chdtri(n - 1, GEOMETRY_ALPHA))


def sigma_of_mean_db(claimed: np.ndarray) -> float:
    """The standard deviation [dB] of one receiver's mean residual over frames sent from ``claimed`` (W, 3),
    if the sender is where it says: the shadowing is one field over place (zuav.remoteid.broadcast), so
    frames from nearby places share it, sigma^2 mean_jk exp(-d_jk / corr), and fast fading averages as
    sigma_f^2 / W. A drone that hovers keeps its whole shadowing in the mean; one that crossed many
    correlation distances averages it down."""
    d = np.linalg.norm(claimed[:, None, :] - claimed[None, :, :], axis=2)
    shared = float(np.exp(-d / SHADOWING_CORRELATION_M).mean())
    return float(np.sqrt(SHADOWING_DB ** 2 * shared + FAST_FADING_DB ** 2 / len(claimed)))


def localise(receivers: np.ndarray, rssi: np.ndarray, start_xy: np.ndarray, z: float) -> np.ndarray | None:
    """Transmitter (x, y) and power fitted to RSSIs at receivers (M >= 3) in free space at 2.44 GHz, from
    start_xy (Gauss-Newton on RSSI_i = P - 20 log10 d_i - FSPL(1 m)); None if it does not converge (no
    position is then claimed, and nothing is flagged)."""
    fspl_1m = float(free_space_path_loss_db(1.0, BAND_HZ))
    x = np.array([start_xy[0], start_xy[1], float(np.max(rssi)) + 60.0])
    for _ in range(30):
        dxy = x[0:2] - receivers[:, 0:2]
        d = np.sqrt((dxy ** 2).sum(axis=1) + (z - receivers[:, 2]) ** 2)
        d = np.maximum(d, 1.0)
        model = x[2] - 20.0 * np.log10(d) - fspl_1m
        r = rssi - model
        k = 20.0 / np.log(10.0) / (d * d)
        J = np.column_stack([-k * dxy[:, 0], -k * dxy[:, 1], np.ones(d.size)])  # d(model)/d(x, y, P)
        step, *_ = np.linalg.lstsq(J, r, rcond=None)
        x = x + step
        if not np.all(np.isfinite(x)) or np.linalg.norm(x[0:2] - start_xy) > 1e4:
            return None  # diverged: these RSSIs fit no transmitter nearby
        if np.linalg.norm(step[0:2]) < 0.1:
            return x
    return None  # not converged


class TrackChecks:
    """The running state of the checks on one track, and the time each first flagged it."""

    def __init__(self, n_receivers: int) -> None:
        self.residuals = [collections.deque(maxlen=RSSI_WINDOW) for _ in range(n_receivers)]
        self.rssi = [collections.deque(maxlen=RSSI_WINDOW) for _ in range(n_receivers)]
        self.claimed = collections.deque(maxlen=RSSI_WINDOW)
        self.emitter_estimate: np.ndarray | None = None  # fitted transmitter position (localisation)
        self._far_run = 0
        self._tdoa_run = 0
        self._counter: tuple[int, bytes] | None = None
        self.flags: dict[str, float] = {}
        self._last: tuple[float, np.ndarray] | None = None

    def frame(self, t: float, counter: int, frame: bytes) -> None:
        """Every frame of the sender: its counter must move on when the content changes, and forward."""
        if self._counter is not None:
            last, content = self._counter
            step = (counter - last) % 256
            if (step == 0 and frame != content) or step > 128:
                self.flag("counter", t)
        self._counter = (counter, frame)

    def flag(self, name: str, t: float) -> None:
        self.flags.setdefault(name, round(t, 3))

    def tdoa(self, t: float, claimed: np.ndarray, receivers: np.ndarray, toa_s: np.ndarray, heard: np.ndarray,
             sigma_s: float) -> None:
        """The arrival times at the receivers that heard the frame against the claimed position."""
        idx = np.flatnonzero(heard)
        if idx.size < 3:
            return
        r = toa_s[idx] - np.linalg.norm(receivers[idx] - claimed, axis=1) / SPEED_OF_LIGHT
        stat = float(((r - r.mean()) ** 2).sum()) / sigma_s ** 2
        self._tdoa_run = self._tdoa_run + 1 if stat > geometry_limit(int(idx.size)) else 0
        if self._tdoa_run >= TDOA_RUN:
            self.flag("tdoa", t)

    def location(self, t: float, claimed: np.ndarray, speed_h: float, timestamp: float, receivers: np.ndarray,
                 rssi: np.ndarray, heard: np.ndarray, transport: str) -> None:
        expected = TX_POWER_DBM[transport] - free_space_path_loss_db(np.linalg.norm(receivers - claimed, axis=1), BAND_HZ)
        for i in np.flatnonzero(heard):
            self.residuals[i].append(float(rssi[i] - expected[i]))
            self.rssi[i].append(float(rssi[i]))
        self.claimed.append(claimed)
        full = [i for i, r in enumerate(self.rssi) if len(r) >= RSSI_WINDOW]
        s = sigma_of_mean_db(np.array(self.claimed)) if len(self.claimed) >= RSSI_WINDOW else None
        if len(full) >= 3 and s is not None:
            where = np.mean(np.array(self.claimed), axis=0)
            fit = localise(receivers[full], np.array([np.mean(self.rssi[i]) for i in full]), where[0:2], where[2])
            if fit is not None:
                self.emitter_estimate = np.array([fit[0], fit[1], where[2]])
                far = np.linalg.norm(fit[0:2] - where[0:2]) > LOCALISATION_M_PER_DB * s
                self._far_run = self._far_run + 1 if far else 0
                if self._far_run >= LOCALISATION_RUN:
                    self.flag("localisation", t)
        means = np.array([np.mean(r) for r in self.residuals if len(r) >= RSSI_WINDOW])
        if means.size and s is not None:
            if means.size >= 2 and float(((means - means.mean()) ** 2).sum()) / s ** 2 > geometry_limit(int(means.size)):
                self.flag("rssi_geometry", t)
            if abs(float(np.mean(means))) > POWER_SPREAD_DB + RANGE_SIGMAS * s / means.size ** 0.5:
                self.flag("rssi_range", t)
        if timestamp < 0xFFFF and abs(((t % 3600.0) - timestamp + 1800.0) % 3600.0 - 1800.0) > TIMESTAMP_S:
            self.flag("timestamp", t)
        if self._last is not None and t > self._last[0]:
            dt = t - self._last[0]
            implied = float(np.linalg.norm((claimed - self._last[1])[0:2])) / dt
            if implied > MAX_SPEED_M_S or (dt <= 2.0 and abs(implied - speed_h) > SPEED_MISMATCH_M_S):
                self.flag("kinematics", t)
        self._last = (t, claimed)


def duplicate_ids(tracks: dict, t: float) -> None:
    """Flag every track whose UAS ID another sender far away also uses (tracks: emitter -> Track)."""
    by_id: dict[str, list] = collections.defaultdict(list)
    for tr in tracks.values():
        if tr.uas_id and tr.points:
            by_id[tr.uas_id].append(tr)
    for same in by_id.values():
        for a in same:
            if any(b is not a and np.linalg.norm(a.points[-1][1] - b.points[-1][1]) > DUPLICATE_M for b in same):
                a.checks.flag("duplicate_id", t)
