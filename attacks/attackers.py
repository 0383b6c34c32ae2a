"""Attackers: an emitter plus a strategy, stepped once per lockstep step on what they observe.

An :class:`Attacker` is built from a scenario's ``[[attackers]]`` entry. In every step it learns what it
can see — the time, and its targets' true positions and velocities at the step's start (what the UAVs
published at the end of the step before), seen through a tracker with ``tracker_sigma_m`` of noise
and ``tracker_latency_s`` of delay (what it knows is that old, not extrapolated) — decides whether it is on (:mod:`zuav.attacks.activation`) and returns
the :class:`~zuav.models.propagation.Emission` it puts on the air during that step. The attacker agent
(``zuav attacker`` / ``zuav jammer``) and the batch runtime call the same object, so both runtimes
compute the same emissions. A victim knows nothing of the attacker except what reaches its sensors.

Kinds: ``jammer`` (noise on gnss-l1, 2.4ghz or 900mhz with a waveform's Q), ``gnss-spoof`` (strategies
in :mod:`zuav.attacks.gnss`, plus meacon and time-only (a clock offset, optionally drifting); multi-victim as one physical transmitter — every captured receiver reports
the same fake position, Tippenhauer et al. CCS 2011 — or as idealised per-victim offsets, as SwarmFuzz
assumes), ``acoustic`` (a tone at the gyro's resonance), ``optical-pattern`` (a pattern moving on the
ground below the vehicle), ``laser`` (dazzling the flow camera) and ``net-inject`` (forged inter-UAV
broadcasts under another drone's id: injected positions, or its state replayed late).
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from zuav.attacks.activation import Activation
from zuav.attacks.gnss import SpoofProfile
from zuav.models.noise import counter_normals
from zuav.models.propagation import (GNSS_ANTENNA_GAIN_DBI, WAVEFORM_Q, Emission, chirp_q,
                                     free_space_path_loss_db)
from zuav.models.sensors.gnss import capture_power_dbm
from zuav.scenario import ATTACKER_MEDIUM, BAND_HZ
from zuav.scenario import Attacker as AttackerSpec

KIND_EMISSION = {"jammer": "noise_jammer", "gnss-spoof": "gnss_spoofer", "acoustic": "tone",
                 "optical-pattern": "pattern", "laser": "laser", "mag-spoof": "coil", "lidar-spoof": "lidar-spoof",
                 "range-spoof": "range-spoof"}

Observed = dict[int, tuple[np.ndarray, np.ndarray]]  # vehicle id -> true (pos ENU, vel ENU) at the step's start


class Attacker:
    def __init__(self, spec: AttackerSpec, seed: int, step_dt: float, vehicle_ids: list[int],
                 capture_power_dbm_: float | None = None) -> None:
        self.spec = spec
        # the counterfeit power that takes the scenario's receivers (power control aims its margin over it)
        self.capture_power_dbm = capture_power_dbm() if capture_power_dbm_ is None else capture_power_dbm_
        self.name = spec.id
        self.kind = spec.kind
        self.medium = ATTACKER_MEDIUM[spec.kind]
        self.step_dt = step_dt
        self.targets = list(spec.targets) if spec.targets else list(vehicle_ids)
        self.activation = Activation(spec.activation)
        self.profile = SpoofProfile(spec.strategy, spec.offset_enu, spec.speed_m_s, spec.accel_m_s2,
                                    spec.target_enu, spec.consistent_velocity)
        # the tracker's noise: a draw per (attacker, target, step) from a counter-based stream
        # (zuav.models.noise.counter_normals), so it is the same in every runtime whatever the order and number
        # of targets seen in a step
        self._seed = [seed, zlib.crc32(spec.id.encode())]
        self.active = False
        self._time_t0 = 0.0  # time-only spoofing: the onset
        self._range_t0 = 0.0  # range-spoof: the onset
        self.events: list[tuple[float, str, str]] = []  # (t, kind, detail): attack_start / attack_end
        self._path = np.asarray(spec.path, float).reshape(-1, 4)
        self._history: list[tuple[float, Observed]] = []  # what the tracker saw, for its latency
        self.tracking_error: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id -> seen minus true (pos, vel)
        self._replay: list[tuple[float, np.ndarray, np.ndarray]] = []  # net-inject replay: what it saw

    # -- what the attacker knows -------------------------------------------------------------------
    def position(self, t: float) -> np.ndarray:
        if not len(self._path):
            return np.asarray(self.spec.pos, float)
        p = self._path
        return np.array([np.interp(t, p[:, 0], p[:, i]) for i in (1, 2, 3)])

    def _velocity(self, t: float) -> np.ndarray:
        if len(self._path) < 2:
            return np.zeros(3)
        h = 0.5 * self.step_dt
        return (self.position(t + h) - self.position(t - h)) / (2.0 * h)

    def _seen(self, t: float, observed: Observed) -> tuple[list[int], np.ndarray, np.ndarray]:
        """The targets as the tracker reports them at t: tracker_latency_s old, with tracker_sigma_m of
        noise on the position; and how far that is from the truth now (``tracking_error``)."""
        now = observed
        perfect = self.spec.tracker == "perfect"
        latency = 0.0 if perfect else self.spec.tracker_latency_s
        sigma = 0.0 if perfect else self.spec.tracker_sigma_m
        if latency > 0:
            self._history.append((t, observed))
            while len(self._history) > 1 and self._history[1][0] <= t - latency + 1e-9:
                self._history.pop(0)
            observed = self._history[0][1]  # the newest report at least `latency` old (the first one, early on)
        ids = [v for v in self.targets if v in observed]
        self.tracking_error = {}
        if not ids:
            return [], np.zeros((0, 3)), np.zeros((0, 3))
        pos = np.array([observed[v][0] for v in ids], float)
        vel = np.array([observed[v][1] for v in ids], float)
        if sigma > 0:
            k = int(round(t / self.step_dt))
            pos = pos + sigma * counter_normals(self._seed, ids, k, 3)
        if latency > 0 or sigma > 0:
            self.tracking_error = {v: (pos[j] - now[v][0], vel[j] - now[v][1]) for j, v in enumerate(ids) if v in now}
        return ids, pos, vel

    def net_packet(self, t: float, observed: Observed) -> tuple[int, np.ndarray, np.ndarray] | None:
        """A net injector's forged broadcast for the step starting at t: (claimed id, position, velocity) or
        None while it is off (zuav.models.swarm hears it as the claimed drone's own)."""
        ids, pos, vel = self._seen(t, observed)
        on = self.activation.evaluate(t, self.position(t), pos)
        if on != self.active:
            self.events.append((t, "attack_start" if on else "attack_end", f"{self.name} ({self.kind})"))
        self.active = on
        s = self.spec
        if s.net_mode == "replay" and ids:
            self._replay.append((t, pos[0].copy(), vel[0].copy()))
            while len(self._replay) > 1 and self._replay[1][0] <= t - s.delay_s + 1e-9:
                self._replay.pop(0)
        if not on or not ids:
            return None
        if s.net_mode == "replay":
            _, p, v = self._replay[0]
            return ids[0], p, v
        return ids[0], pos[0] + np.asarray(s.offset_enu, float), vel[0]

    def set_user(self, on: bool) -> None:
        self.activation.set_user(on)

    # -- one step --------------------------------------------------------------------------------------
    def emission(self, t: float, observed: Observed) -> Emission:
        """What the attacker emits during the step that starts at t, having seen ``observed``."""
        s = self.spec
        own = self.position(t)
        ids, pos, vel = self._seen(t, observed)
        on = self.activation.evaluate(t, own, pos)
        onset = on and not self.active
        if on != self.active:
            self.events.append((t, "attack_start" if on else "attack_end", f"{self.name} ({self.kind})"))
            if not on:
                self.profile.reset()
        self.active = on
        base = dict(emitter=self.name, medium=self.medium, kind=KIND_EMISSION[s.kind], pos_enu=tuple(own),
                    active=on)
        if self.medium == "rf":
            center, bw = BAND_HZ[s.band]
            base.update(eirp_dbm=s.eirp_dbm, center_hz=center, bandwidth_hz=bw)
        if s.kind == "jammer":
            q = chirp_q(s.sweep_mhz * 1e6) if s.waveform == "chirp" else WAVEFORM_Q[s.waveform]
            return Emission(**base, waveform_q=q)
        if s.kind == "gnss-spoof":
            return self._spoof(t, base, on, onset, ids, pos, vel)
        if s.kind == "acoustic":
            keying = {"dos": 1.0, "switching": 0.0, "side-swing": s.swing_asymmetry}[s.acoustic_mode]
            return Emission(**base, spl_1m_db=s.spl_1m_db, freq_hz=s.freq_hz, keying=keying)
        if s.kind == "laser":
            return Emission(**base, power_w=s.power_w, divergence_rad=s.divergence_rad)
        if s.kind == "mag-spoof":
            return Emission(**base, moment_am2=tuple(float(x) for x in s.moment_am2))
        if s.kind == "range-spoof":  # the offset grows from the onset at speed_m_s (a step would be gated)
            if onset:
                self._range_t0 = t
            grown = min(abs(s.range_offset_m), s.speed_m_s * max(t - self._range_t0, 0.0))
            return Emission(**base, reach_m=s.reach_m, range_offset_m=math.copysign(grown, s.range_offset_m),
                            radius_m=s.radius_m)
        if s.kind == "lidar-spoof":
            return Emission(**base, standoff_m=s.standoff_m, width_deg=s.width_deg, lidar_mode=s.lidar_mode,
                            reach_m=s.reach_m)
        return Emission(**base, pattern_vel_enu=tuple(s.pattern_vel_enu), radius_m=s.radius_m)

    def _spoof(self, t, base, on, onset, ids, pos, vel) -> Emission:
        s = self.spec
        extra = dict(spoof_eph_m=s.spoof_eph_m)
        if s.power_margin_db is not None and len(ids):  # power control: margin over the sky at the nearest target
            d = float(np.min(np.linalg.norm(pos - np.asarray(base["pos_enu"], float), axis=1)))
            need = (self.capture_power_dbm + s.power_margin_db - GNSS_ANTENNA_GAIN_DBI
                    + float(free_space_path_loss_db(d, base["center_hz"])))
            base["eirp_dbm"] = min(need, s.eirp_dbm)
        if s.strategy == "meacon":  # replay what the antenna received delay_s ago: its own position then
            return Emission(**base, **extra, spoof_absolute=True,
                            spoof_pos_enu=tuple(self.position(t - s.delay_s)),
                            spoof_vel_enu=tuple(self._velocity(t - s.delay_s)))
        if s.strategy == "time":  # time-only: the true position, a shifted clock
            if onset:
                self._time_t0 = t
            dt_clock = s.time_offset_s + s.time_drift * (t - self._time_t0)
            return Emission(**base, **extra, spoof_time_offset_s=dt_clock)
        lead = pos[0] if len(ids) else None
        if on:
            self.profile.advance(t, self.step_dt, onset, lead)
        delta, rate = self.profile.delta, self.profile.velocity_offset
        if s.multi == "transmitter":
            if lead is None:  # nothing to aim at: a counterfeit of the spoofer's own position
                fake_p, fake_v = self.position(t), np.zeros(3)
            else:  # predicted to when it is received (one lockstep step after the observation)
                fake_p = lead + vel[0] * self.step_dt + delta
                fake_v = vel[0] + rate
            return Emission(**base, **extra, spoof_absolute=True, spoof_pos_enu=tuple(fake_p),
                            spoof_vel_enu=tuple(fake_v))
        # per victim, the counterfeit is built on where the tracker saw that victim: its error (noise,
        # latency) is in the offset from the truth each receiver gets (Tanil et al., IEEE TAES 2018: what
        # an INS monitor can see of a spoofer that does not track its victim perfectly)
        victims = tuple(self.targets)
        zero = (np.zeros(3), np.zeros(3))
        errs = [self.tracking_error.get(v, zero) for v in victims]
        return Emission(**base, **extra, spoof_pos_offset_enu=tuple(delta), spoof_vel_offset_enu=tuple(rate),
                        victims=victims, victim_pos_offsets=tuple(tuple(delta + e[0]) for e in errs),
                        victim_vel_offsets=tuple(tuple(rate + e[1]) for e in errs))


def scenario_attackers(scn, step_dt: float) -> list[Attacker]:
    ids = [v.id for v in scn.vehicles]
    return [Attacker(a, scn.seed, step_dt, ids, scenario_capture_power_dbm(scn)) for a in scn.attackers]


def scenario_capture_power_dbm(scn) -> float:
    """The counterfeit power at the antenna that takes this scenario's GNSS receivers (its receiver class
    and capture rule: zuav.models.sensors.gnss.capture_power_dbm)."""
    import dataclasses

    from zuav.models.sensors.gnss import receiver_params

    p = dataclasses.replace(receiver_params(scn.sensors.gnss_receiver), capture=scn.sensors.gnss_capture)
    return capture_power_dbm(p)
