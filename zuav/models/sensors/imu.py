"""IMU: 3-axis gyroscope and accelerometer (specific force), body FLU.

Model per axis: y = clip(x + b + sigma_d * n, -range, range), with a bias b that starts at a turn-on
value and drifts about it as a first-order Gauss-Markov process of the plugin's correlation time. The discrete white-noise sigma is the noise
density times sqrt(sample rate). Defaults are those PX4's Gazebo IMU plugin takes from the ADIS16448
datasheet (PX4-SITL_gazebo gazebo_imu_plugin.h, kDefaultAdis*).

Acoustic injection (Son et al., USENIX Security 2015): sound near a MEMS gyroscope's drive resonance
moves its proof mass; the sensor's sampling aliases the tone to a low frequency |f - k f_s| that the
flight controller sees as a rotation. The response falls off with detuning as a second-order
resonance of the given bandwidth around each axis's own resonance (a tone hits mostly one axis).

The accelerometer has its own resonant path (WALNUT: Trippel et al., EuroS&P 2017; the MPU-6050's
accelerometer resonance measured at 11.6 kHz by Wang et al., Sensors 19(14):3083, 2019). Sound near it
moves the proof mass by A (m/s^2) at the tone's frequency, and two circuit flaws turn that into output:

* output biasing: the front end clips the sum of the true specific force and the tone at its rails;
  the clipped sinusoid's mean, which is all the low-pass after the ADC keeps, is offset from the true
  value (`clipped_mean`). With 1 g on the axis the upper rail is reached first, so the mean falls:
  the inertial navigation believes it is falling, the case PX4's vertical-acceleration check exists for.
* output control: without an analog anti-alias filter the tone is sampled at the accelerometer's rate
  and aliases to |f - k fs|, a slow sinusoid the attacker chooses; keyed half-cycles (switching) leave a
  net bias, as for the gyro.

Samples that reach the rails are reported as clipped (``ImuReading.accel_clipped``), PX4's
delta_vel_clipping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from zuav.models.effects import Effects, FaultState
from zuav.models.noise import NoiseBank
from zuav.models.sensors.base import Truth


@numba.njit(cache=True)
def _sample(rates, force, noise, gyro_bias, accel_bias, g_sigma, a_sigma, g_walk, a_walk, g_phi, a_phi, g_range,
            a_range, gyro, accel, g_turn_on, a_turn_on):
    for v in range(rates.shape[0]):
        for i in range(3):
            # Gauss-Markov drift about the turn-on bias (Gazebo IMU plugin, Maybeck 4-114)
            gyro_bias[v, i] = g_turn_on[v, i] + g_phi * (gyro_bias[v, i] - g_turn_on[v, i]) + noise[v, 6 + i] * g_walk
            accel_bias[v, i] = a_turn_on[v, i] + a_phi * (accel_bias[v, i] - a_turn_on[v, i]) + noise[v, 9 + i] * a_walk
            g = rates[v, i] + gyro_bias[v, i] + noise[v, i] * g_sigma
            a = force[v, i] + accel_bias[v, i] + noise[v, 3 + i] * a_sigma
            gyro[v, i] = min(max(g, -g_range), g_range)
            accel[v, i] = min(max(a, -a_range), a_range)


@dataclass(frozen=True)
class ImuParams:
    gyro_noise_density: float = 2.0 * 35.0 / 3600.0 / 180.0 * math.pi  # rad/s/sqrt(Hz), ADIS16448 via PX4 SITL
    gyro_random_walk: float = 2.0 * 4.0 / 3600.0 / 180.0 * math.pi  # rad/s^2/sqrt(Hz), kDefaultAdisGyroRandomWalk (3.88e-5)
    gyro_bias_correlation_time_s: float = 1000.0  # s, kDefaultAdisGyroBiasCorrelationTime (gazebo_imu_plugin.h)
    gyro_turn_on_bias_sigma: float = 0.5 / 180.0 * math.pi  # rad/s, ADIS16448 via PX4 SITL
    accel_noise_density: float = 2.0 * 2.0e-3  # m/s^2/sqrt(Hz), ADIS16448 via PX4 SITL
    accel_random_walk: float = 2.0 * 3.0e-3  # m/s^3/sqrt(Hz), ADIS16448 via PX4 SITL
    accel_bias_correlation_time_s: float = 300.0  # s, kDefaultAdisAccelerometerBiasCorrelationTime
    accel_turn_on_bias_sigma: float = 20.0e-3 * 9.8  # m/s^2, ADIS16448 via PX4 SITL
    gyro_range: float = 1000.0 / 180.0 * math.pi  # rad/s, ADIS16448 datasheet (+-1000 deg/s)
    accel_range: float = 18.0 * 9.80665  # m/s^2, ADIS16448 datasheet (+-18 g)
    # acoustic response of the gyro
    # drive-mode resonance per axis x, y, z: InvenSense MPU-6000/6050 datasheet "gyroscope mechanical
    # frequencies", typ. 33 / 30 / 27 kHz (../shared/reference/attacks-remoteid.md §2.1)
    gyro_resonance_hz: tuple[float, float, float] = (33.0e3, 30.0e3, 27.0e3)
    gyro_resonance_bandwidth_hz: float = 200.0  # [D] -3 dB width; Son et al. found resonances by scanning in ~100 Hz steps
    # [D] at resonance, calibrated to the range reported for Son et al.'s attack: a 140 dB source downs the
    #   drone out to 40 m with spherical spreading alone (the level at the gyro ~108 dB, where this gives a
    #   2 rad/s tone: what zuav's rate loop no longer holds, seeds 1-5 of scenarios/acoustic-range.toml).
    #   Son et al.'s lab figure, a resonant output std "dozens of times" the normal one (~0.014 rad/s here)
    #   at ~110 dB (6.3 Pa), would be ~0.5 rad/s, 4.9 times less: the residual, stated in docs/architecture.md
    gyro_acoustic_rad_s_per_pa: float = 0.39
    internal_sample_hz: float = 819.2  # ADIS16448 datasheet internal sample rate (aliases the injected tone)
    # how the gyro's tone reaches its output: "sampling", aliased by the sampler, |f - k fs|; or
    # "demodulation", mixed down by the sense channel's demodulation at the axis's drive frequency,
    # |f - f_drive| (a vibratory gyro's drive and sense modes matched at its resonance)
    gyro_alias: str = "sampling"
    # fractional sigma of the part's clock (its sample clock, or the drive oscillator that clocks a
    # vibratory gyro) against nominal, drawn per vehicle at turn-on: the aliased tone's frequency moves with
    # it (Tu et al., USENIX Security 2018: drift keeps naive injection from holding a phase). 0: exact
    clock_sigma: float = 0.0
    part: str = "zuav-default"  # the name of this parameter set in IMU_PARTS
    # acoustic response of the accelerometer (WALNUT's resonant path)
    # per axis x, y, z: the MPU-6050 accelerometer's failure frequency under sound, 11,566 Hz (Wang et al.,
    #   "Investigation of Acoustic Injection on the MPU6050 Accelerometer", Sensors 19(14):3083, 2019:
    #   experiment and finite-element model agree); the same for each axis [D] (one proof-mass design)
    accel_resonance_hz: tuple[float, float, float] = (11566.0, 11566.0, 11566.0)
    accel_resonance_bandwidth_hz: float = 200.0  # [D] -3 dB width, as the gyro's
    # [D] proof-mass acceleration per pascal at resonance: 4 m/s^2/Pa puts the front end's clipping onset
    #   (15 g of tone over the 1 g on the z axis) at ~125 dB SPL at the sensor, a loudspeaker a metre away
    #   (WALNUT biased its parts with consumer speakers at close range; its per-part levels are not used)
    accel_acoustic_m_s2_per_pa: float = 4.0
    # front-end rails: the ADC's full scale at the +-16 g range PX4 configures on InvenSense parts
    #   (PX4 src/drivers/imu/invensense/mpu6000: ACCEL_CONFIG AFS_SEL 16 g; MPU-6000 datasheet 6.2)
    accel_front_end_clip: float = 16.0 * 9.80665
    accel_internal_sample_hz: float = 1000.0  # MPU-6000 datasheet 6.2: accelerometer output data rate <= 1 kHz
    # the MPU-6000's only filter is digital, after the ADC (DLPF, datasheet 6.2): nothing ahead of the
    #   sampler removes the tone (WALNUT's "insufficient anti-aliasing"); 1 = no analog anti-alias filter
    accel_antialias_gain: float = 1.0
    accel_dlpf_hz: float = 260.0  # MPU-6000 DLPF_CFG = 0 bandwidth (datasheet register 26), first order [D]

    @staticmethod
    def ideal() -> "ImuParams":
        return ImuParams(gyro_noise_density=0.0, gyro_random_walk=0.0, gyro_turn_on_bias_sigma=0.0,
                         accel_noise_density=0.0, accel_random_walk=0.0, accel_turn_on_bias_sigma=0.0)


_DEG = math.pi / 180.0
_G = 9.80665
# IMU parts, each parameter from one part (or marked):
# * "zuav-default": the parameters above: the ADIS16448's noise (via PX4 SITL) and sampling, the MPU-6000's
#   gyro resonances, the MPU-6050's accelerometer resonance. Mixed, and what scenarios/acoustic-range.toml is
#   calibrated with; kept as the default so that calibration and #8's scenarios stand.
# * "mpu6000": InvenSense MPU-6000 (datasheet PS-MPU-6000A-00 rev 3.4) as PX4 configures it: rate noise
#   spectral density 0.005 deg/s/sqrt(Hz) and accelerometer 400 ug/sqrt(Hz) (6.1, 6.2); +-2000 deg/s and
#   +-16 g; gyro mechanical frequencies 33 / 30 / 27 kHz (6.1), demodulated at the drive frequency; the
#   accelerometer sampled at 1 kHz (6.2); its clock from a gyro's MEMS oscillator, "a variation of +-1 % over
#   temperature" (7.15), as 3 sigma [D]. Bias instability and turn-on biases are not in the datasheet
#   (the default's are kept).
# * "l3gd20": ST L3GD20 (datasheet DocID022116): rate noise density 0.03 deg/s/sqrt(Hz), +-2000 deg/s,
#   760 Hz output data rate; drive resonance ~20 kHz (Son et al., USENIX Security 2015 [M]), demodulated; its
#   clock as the MPU-6000's [D]. The accelerometer's parameters are the default's (it has none).
IMU_PARTS: dict[str, ImuParams] = {
    "zuav-default": ImuParams(),
    "mpu6000": ImuParams(part="mpu6000", gyro_noise_density=0.005 * _DEG, accel_noise_density=400e-6 * _G,
                         gyro_range=2000.0 * _DEG, accel_range=16.0 * _G, internal_sample_hz=8000.0,
                         gyro_alias="demodulation", clock_sigma=0.01 / 3.0),
    "l3gd20": ImuParams(part="l3gd20", gyro_noise_density=0.03 * _DEG, gyro_range=2000.0 * _DEG,
                        gyro_resonance_hz=(20.0e3, 20.0e3, 20.0e3), internal_sample_hz=760.0,
                        gyro_alias="demodulation", clock_sigma=0.01 / 3.0),
}


def imu_part(name: str, ideal: bool = False) -> ImuParams:
    """The parameters of IMU part ``name`` (IMU_PARTS); ideal: its noises and biases off."""
    import dataclasses

    if name not in IMU_PARTS:
        raise ValueError(f"unknown IMU part {name!r}; known: {', '.join(IMU_PARTS)}")
    p = IMU_PARTS[name]
    if ideal:
        p = dataclasses.replace(p, gyro_noise_density=0.0, gyro_random_walk=0.0, gyro_turn_on_bias_sigma=0.0,
                                accel_noise_density=0.0, accel_random_walk=0.0, accel_turn_on_bias_sigma=0.0)
    return p


# A second IMU of another make for redundancy: an ST L3GD20-class gyro, drive resonance ~20 kHz (Son et al.,
# USENIX Security 2015, via ../shared/reference/attacks-remoteid.md §2.1 [M]); otherwise the same model
SECOND_IMU_RESONANCE_HZ = 20.0e3

P_REF_PA = 20e-6  # reference sound pressure of dB SPL (ISO 1683)


def acoustic_gyro_amplitude(p: ImuParams, spl_db: np.ndarray, freq_hz: np.ndarray) -> np.ndarray:
    """Amplitude [rad/s] per gyro axis (N, 3) of the tone injected by sound of spl_db at freq_hz (N,):
    a Lorentzian around each axis's resonance."""
    pressure = P_REF_PA * 10.0 ** (np.asarray(spl_db, float) / 20.0)
    res = np.asarray(p.gyro_resonance_hz, float)
    detune = 2.0 * (np.asarray(freq_hz, float)[..., None] - res) / p.gyro_resonance_bandwidth_hz
    return p.gyro_acoustic_rad_s_per_pa * pressure[..., None] / np.sqrt(1.0 + detune ** 2)


def acoustic_accel_amplitude(p: ImuParams, spl_db: np.ndarray, freq_hz: np.ndarray) -> np.ndarray:
    """Amplitude [m/s^2] per accelerometer axis (N, 3) of the proof mass's motion under sound of spl_db at
    freq_hz (N,). The proof mass is a damped second-order resonator driven by the pressure: |H| =
    1 / sqrt((1 - r^2)^2 + (r / Q)^2), r = f / f0, Q = f0 / bandwidth, scaled to the given response at
    resonance. Far above resonance it falls as (f0 / f)^2 (a Lorentzian's tails would stay far too high)."""
    pressure = P_REF_PA * 10.0 ** (np.asarray(spl_db, float) / 20.0)
    f0 = np.asarray(p.accel_resonance_hz, float)
    q = f0 / p.accel_resonance_bandwidth_hz
    r = np.asarray(freq_hz, float)[..., None] / f0
    h = 1.0 / np.sqrt((1.0 - r * r) ** 2 + (r / q) ** 2)
    return p.accel_acoustic_m_s2_per_pa * pressure[..., None] * h / q


def _excess(c: np.ndarray) -> np.ndarray:
    """E[max(sin(theta) - c, 0)] over a uniform phase: (sqrt(1 - c^2) - c acos(c)) / pi inside [-1, 1]."""
    cc = np.clip(c, -1.0, 1.0)
    inside = (np.sqrt(1.0 - cc * cc) - cc * np.arccos(cc)) / math.pi
    return np.where(c >= 1.0, 0.0, np.where(c <= -1.0, -c, inside))


def clipped_mean(x: np.ndarray, amp: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Mean over a cycle of clip(x + amp sin(theta), lo, hi): what a low-pass after a clipping front end
    reports for a value x under a fast tone of amplitude amp (closed form; x when nothing clips)."""
    a = np.maximum(amp, 1e-12)
    return x - a * _excess((hi - x) / a) + a * _excess((x - lo) / a)


def aliased_hz(freq_hz: np.ndarray, sample_hz: float) -> np.ndarray:
    """The frequency a tone at freq_hz appears at after sampling at sample_hz: |f - round(f / fs) fs|."""
    f = np.asarray(freq_hz, float)
    return np.abs(f - np.round(f / sample_hz) * sample_hz)


@dataclass
class ImuReading:
    gyro: np.ndarray  # (N, 3) rad/s FLU
    accel: np.ndarray  # (N, 3) m/s^2 FLU, specific force
    present: np.ndarray  # (N,) bool
    accel_clipped: np.ndarray | None = None  # (N,) bool: a sample reached the rails (None: nothing could)


class Imu:
    """Gyro and accelerometer of N vehicles, sampled every physics step."""

    name = "imu"
    rate_hz = None  # every physics step

    def __init__(self, params: ImuParams, noise: NoiseBank, turn_on: np.ndarray, faults: FaultState,
                 name: str = "imu", clock_draw: np.ndarray | None = None) -> None:
        self.name = name  # "imu2": a vehicle's second IMU (its own faults, noise and resonance)
        self.params = params
        self.faults = faults
        self.noise = noise  # dim 12: gyro white, accel white, gyro walk, accel walk
        n = turn_on.shape[0]
        self.gyro_turn_on = turn_on[:, 0:3] * params.gyro_turn_on_bias_sigma
        self.accel_turn_on = turn_on[:, 3:6] * params.accel_turn_on_bias_sigma
        self.gyro_bias = self.gyro_turn_on.copy()
        self.accel_bias = self.accel_turn_on.copy()
        self.gyro = np.zeros((n, 3))
        self.accel = np.zeros((n, 3))
        self.all_present = np.ones(n, dtype=bool)
        # each vehicle's part's clock against nominal (fraction), from its standard-normal draw (N,)
        self.clock_error = (np.zeros(n) if clock_draw is None or params.clock_sigma == 0.0
                            else params.clock_sigma * np.asarray(clock_draw, float).reshape(n))
        self._coeffs_dt = None
        self._coeffs = ()  # the present mask of a reading nothing interfered with

    def measure(self, truth: Truth, effects: Effects) -> ImuReading:
        self.sample(truth.mean_rates_flu, truth.specific_force_flu, truth.dt)
        gyro, accel, present = self.gyro, self.accel, self.all_present
        if effects.acoustic:
            p = self.params
            amp = acoustic_gyro_amplitude(p, effects.imu_acoustic_spl_db, effects.imu_acoustic_freq_hz)
            freq = effects.imu_acoustic_freq_hz
            tone = amp * np.sin(2.0 * np.pi * self.gyro_alias_hz(freq) * truth.t)
            # switching / side-swing: the attacker keys the tone on the alias it expects of a nominal part;
            # a part whose clock is off aliases elsewhere and the keying drifts across its cycles
            expected = np.sin(2.0 * np.pi * self.gyro_alias_hz(freq, nominal=True) * truth.t)
            tone = np.where(expected < 0.0, tone * effects.imu_acoustic_keying[:, None], tone)
            heard = np.isfinite(effects.imu_acoustic_spl_db)[:, None]  # the others' readings untouched
            gyro = np.where(heard, np.clip(gyro + tone, -p.gyro_range, p.gyro_range), gyro)
            accel, clipped = self._accel_under_sound(accel, effects, truth.t, heard)
        fault = effects.fault(self.name)
        if fault is not None or self.faults.tracking:
            values, present = self.faults.apply(fault, np.concatenate([gyro, accel], axis=1), present)
            gyro, accel = values[:, 0:3], values[:, 3:6]
        return ImuReading(gyro, accel, present, clipped if effects.acoustic else None)

    def gyro_alias_hz(self, freq_hz: np.ndarray, nominal: bool = False) -> np.ndarray:
        """(N, 3) the frequency at which a tone of freq_hz (N,) appears on each gyro axis: the sampler's
        alias at this vehicle's sample rate, or the difference from each axis's drive frequency, both
        moved by the vehicle's clock error (nominal: as the datasheet's part, without it)."""
        p = self.params
        f = np.asarray(freq_hz, float)[:, None]
        scale = 1.0 if nominal else (1.0 + self.clock_error)[:, None]
        if p.gyro_alias == "demodulation":
            return np.abs(f - np.asarray(p.gyro_resonance_hz, float)[None, :] * scale)
        fs = p.internal_sample_hz * scale
        return np.broadcast_to(np.abs(f - np.round(f / fs) * fs), (f.shape[0], 3))

    def _accel_under_sound(self, accel, effects, t, heard):
        """The accelerometer under the tone: the clipped mean of the front end (output biasing) plus the
        aliased tone (output control), then the ADC's range; and which vehicles' samples clipped."""
        p = self.params
        freq = effects.imu_acoustic_freq_hz
        amp = np.where(heard, acoustic_accel_amplitude(p, effects.imu_acoustic_spl_db, freq), 0.0)
        rail = p.accel_front_end_clip
        biased = clipped_mean(accel, amp, -rail, rail)
        alias = aliased_hz(freq, p.accel_internal_sample_hz)
        gain = p.accel_antialias_gain / np.sqrt(1.0 + (alias / p.accel_dlpf_hz) ** 2)
        tone = (amp * gain[:, None]) * np.sin(2.0 * np.pi * alias * t)[:, None]
        tone = np.where(tone < 0.0, tone * effects.imu_acoustic_keying[:, None], tone)
        # what is left of the tone rides on the mean; a part of the cycle spent on a rail carries no tone
        out = np.clip(biased + tone, -p.accel_range, p.accel_range)
        clipped = (np.abs(accel) + amp >= rail).any(axis=1)
        return out, clipped

    def sample(self, body_rates: np.ndarray, specific_force: np.ndarray, dt: float) -> None:
        """Sample the IMU over a step of dt seconds; results in ``self.gyro`` and ``self.accel``."""
        _sample(body_rates, specific_force, self.noise.draw(), self.gyro_bias, self.accel_bias, *self.coefficients(dt),
                self.gyro, self.accel, self.gyro_turn_on, self.accel_turn_on)

    def coefficients(self, dt: float) -> tuple:
        """_sample's noise, bias and range coefficients for steps of dt seconds."""
        p = self.params
        if self._coeffs_dt != dt:  # the discrete coefficients of this step length, computed once
            rate_sqrt = math.sqrt(1.0 / dt)
            g_phi = math.exp(-dt / p.gyro_bias_correlation_time_s)
            a_phi = math.exp(-dt / p.accel_bias_correlation_time_s)
            # driving noise of the Gauss-Markov bias, RW sqrt(tau/2 (1 - exp(-2 dt / tau))) (Maybeck 4-114)
            g_walk = p.gyro_random_walk * math.sqrt(0.5 * p.gyro_bias_correlation_time_s * (1.0 - g_phi * g_phi))
            a_walk = p.accel_random_walk * math.sqrt(0.5 * p.accel_bias_correlation_time_s * (1.0 - a_phi * a_phi))
            self._coeffs = (p.gyro_noise_density * rate_sqrt, p.accel_noise_density * rate_sqrt, g_walk, a_walk,
                            g_phi, a_phi, p.gyro_range, p.accel_range)
            self._coeffs_dt = dt
        return self._coeffs
