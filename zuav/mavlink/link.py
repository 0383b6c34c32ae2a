"""The radio link between a vehicle and its ground station: range, loss, latency, capacity and jamming.

Per frame and direction: the received power follows Friis free-space loss from the transmitter
(ground antenna or vehicle) to the receiver; interference is the power sum of every in-band RF
emission (jammers on the link's band, zuav.models.propagation) at the receiver; the bit error rate of
non-coherent (G)FSK, BER = ½·exp(−Eb/N0 / 2) (Proakis, *Digital Communications*, non-coherent binary
FSK), with Eb/N0 = SINR·B/R, gives the packet error rate PER = 1 − (1 − BER)^(8L) for an L-byte frame
(the attack notes' link model, ../shared/reference/attacks-remoteid.md §4.2). A frame also waits for
the air: each direction sends one frame at a time at the air rate, so a flood fills the queue, and a
frame that would wait longer than the queue holds is dropped.

Defaults are a 915 MHz SiK telemetry radio (the 3DR/Holybro radios PX4 and ArduPilot document): 20 dBm
(100 mW) with 2.15 dBi dipoles, 64 kbit/s air rate (SiK AIR_SPEED default 64).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zuav.models.propagation import Emission, free_space_path_loss_db

THERMAL_NOISE_DBM_HZ = -174.0  # kT at 290 K


@dataclass(frozen=True)
class LinkParams:
    center_hz: float = 915e6  # SiK 915 MHz ISM band (FCC part 15 902-928 MHz)
    bandwidth_hz: float = 64e3  # [D] the receiver's noise bandwidth ~ the air rate for GFSK
    bitrate_bps: float = 64e3  # SiK AIR_SPEED default 64 kbit/s
    tx_power_dbm: float = 20.0  # SiK radio, 100 mW
    antenna_gain_dbi: float = 2.15  # half-wave dipole
    noise_figure_db: float = 6.0  # [D] a typical low-cost ISM transceiver front end
    base_latency_s: float = 0.005  # [D] serial and radio processing
    queue_s: float = 1.0  # [D] a frame that would wait longer than this is dropped (radio buffer)
    extra_loss: float = 0.0  # probability of losing a frame besides the physics [D]


def in_band(e: Emission, p: LinkParams) -> bool:
    return e.medium == "rf" and e.active and abs(e.center_hz - p.center_hz) < 0.5 * (e.bandwidth_hz + p.bandwidth_hz)


def interference_dbm(emissions: list[Emission], rx_pos, p: LinkParams) -> float:
    """Power sum of the in-band emissions at rx_pos, dBm (−inf if none); a wider jammer puts only the
    part of its power inside the receiver's bandwidth."""
    total_mw = 0.0
    rx = np.asarray(rx_pos, float)[None, :]
    for e in emissions:
        if not in_band(e, p):
            continue
        d = float(np.linalg.norm(rx[0] - np.asarray(e.pos_enu, float)))
        share = min(1.0, p.bandwidth_hz / max(e.bandwidth_hz, 1.0))
        dbm = e.eirp_dbm + p.antenna_gain_dbi - float(free_space_path_loss_db(np.array([d]), p.center_hz)[0])
        total_mw += share * 10 ** (dbm / 10)
    return 10 * math.log10(total_mw) if total_mw > 0 else -math.inf


def signal_dbm(tx_pos, rx_pos, p: LinkParams) -> float:
    d = float(np.linalg.norm(np.asarray(tx_pos, float) - np.asarray(rx_pos, float)))
    return p.tx_power_dbm + 2 * p.antenna_gain_dbi - float(free_space_path_loss_db(np.array([d]), p.center_hz)[0])


def sinr_db(tx_pos, rx_pos, emissions: list[Emission], p: LinkParams) -> float:
    noise_mw = 10 ** ((THERMAL_NOISE_DBM_HZ + 10 * math.log10(p.bandwidth_hz) + p.noise_figure_db) / 10)
    i = interference_dbm(emissions, rx_pos, p)
    i_mw = 10 ** (i / 10) if math.isfinite(i) else 0.0
    return signal_dbm(tx_pos, rx_pos, p) - 10 * math.log10(noise_mw + i_mw)


def packet_error_rate(sinr: float, nbytes: int, p: LinkParams) -> float:
    ebn0 = 10 ** (sinr / 10) * p.bandwidth_hz / p.bitrate_bps
    ber = 0.5 * math.exp(-ebn0 / 2)
    per = 1.0 - (1.0 - ber) ** (8 * nbytes)
    return 1.0 - (1.0 - per) * (1.0 - p.extra_loss)


class Direction:
    """One direction of one link: frames leave one at a time at the air rate."""

    def __init__(self, p: LinkParams, rng: np.random.Generator) -> None:
        self.p = p
        self.rng = rng
        self.busy_until = 0.0
        self.sent = 0
        self.lost = 0
        self.dropped_queue = 0

    def occupy(self, t: float, nbytes: int) -> None:
        """Another transmitter's frame on the same channel (an attacker's): it takes air time too."""
        start = max(t, self.busy_until)
        airtime = 8 * nbytes / self.p.bitrate_bps
        if start + airtime - t <= self.p.queue_s:
            self.busy_until = start + airtime

    def offer(self, t: float, frame: bytes, sinr: float) -> float | None:
        """When the frame arrives (None if it is lost or the queue is full)."""
        p = self.p
        start = max(t, self.busy_until)
        airtime = 8 * len(frame) / p.bitrate_bps
        if start + airtime - t > p.queue_s:  # no room left in the radio's buffer
            self.dropped_queue += 1
            return None
        self.busy_until = start + airtime
        self.sent += 1
        if self.rng.random() < packet_error_rate(sinr, len(frame), p):
            self.lost += 1
            return None
        return start + airtime + p.base_latency_s
