"""Scenario files (TOML): what to simulate, validated with a clear message naming file and field."""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal

import msgspec

from zuav.models.effects import FAULT_DIMS
from zuav.models.wind import TURBULENCE_W20_M_S, WIND_PROFILES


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
    # GNSS errors correlated in time as PX4's sensor_gps_sim (tau 0.46 s position, 0.20 s velocity), as a
    # real receiver's are (its position solution is filtered); false: white errors of the same sigma
    gnss_correlated_errors: bool = True
    # the GNSS receiver's class (zuav.models.sensors.gnss.RECEIVER_CLASSES): its tracking, reacquisition and
    # acquisition thresholds; "textbook": a conventional receiver's PLL (28 / 33 dB-Hz, Kaplan & Hegarty),
    # "ublox-m8": a u-blox M8's datasheet sensitivities (-166 / -160 / -157 dBm)
    gnss_receiver: Literal["textbook", "ublox-m8"] = "textbook"
    # the GNSS antenna's gain toward terrestrial emitters: 0 dBi everywhere, or an upward patch on a ground
    # plane (+3 dBic at zenith, -7 dBi at the horizon, -20 dBi below: zuav.models.propagation.patch_gain_dbi)
    gnss_antenna: Literal["isotropic", "patch"] = "isotropic"
    # how a spoofer captures the receiver (zuav.models.sensors.gnss): "minimum-power", over the IS-GPS-200
    # minimum on every channel; "per-satellite", over each satellite's own power, the majority of captured
    # channels deciding the solution, with a loss of lock at capture
    gnss_capture: Literal["minimum-power", "per-satellite"] = "minimum-power"
    # the IMU part (zuav.models.sensors.imu.IMU_PARTS): its noises, ranges, resonances, sampling and clock;
    # "zuav-default" is the mixed set the acoustic calibration was made with; imu2_part: the second IMU of
    # vehicles with redundant_imu ("zuav-default": the default's with a 20 kHz resonance)
    imu_part: Literal["zuav-default", "mpu6000", "l3gd20"] = "zuav-default"
    imu2_part: Literal["zuav-default", "mpu6000", "l3gd20"] = "zuav-default"


class Vehicle(msgspec.Struct, forbid_unknown_fields=True):
    id: int
    start: list[float]
    yaw_deg: float = 0.0
    takeoff_time_s: float = 3.0
    takeoff_alt_m: float | None = None  # default: the first waypoint's altitude
    mission: list[list[float]] = []
    mission_end: Literal["land", "rtl", "hold"] = "land"
    redundant_imu: bool = False  # a second IMU of another make, and voting between the two (zuav.runtime.stack)
    remote_id: Literal["bt4", "bt5", "wifi-beacon", "wifi-nan", "off"] = "bt5"  # its broadcast Remote ID transport
    signing: Literal["off", "accept-unsigned", "strict", "misconfigured"] | None = None  # MAVLink: [mavlink].signing
    # who flies it: zuav's own autopilot, PX4 SITL over HIL (TCP [mavlink].hil_port + instance), or
    # ArduPilot SITL over its JSON backend (UDP [mavlink].json_port + instance); distributed runtime only
    autopilot: Literal["zuav", "px4-hil", "ardupilot-json"] = "zuav"
    # its EKF's noises: PX4 EKF2's defaults (conservative floors: the filter believes itself 2-10x worse than
    # it is) or "matched" to the simulated sensors (consistent: zuav.models.estimator.EkfParams.matched)
    ekf: Literal["px4", "matched"] = "px4"
    # seeing and avoiding (zuav.models.avoidance): a 2-D lidar ([lidar]); the planner rejects legs that come
    # closer than [avoidance].clearance_m to what the vehicle knows (mapped obstacles, lidar returns, other
    # drones it hears of). Off by default, as PX4's collision prevention (CP_DIST = -1)
    lidar: bool = False
    avoidance: bool = False
    # drones that talk (zuav.models.swarm): broadcast its estimated position and velocity on the inter-UAV
    # network ([net]); flock: fly its mission as a flock ([flock]) with the drones it hears; check_shared:
    # a shared position the radio's measured range contradicts is not believed (zuav.models.swarm)
    net: bool = False
    flock: bool = False
    check_shared: bool | None = None  # None: the [flock] table's
    # Remote ID heard on board (distributed runtime): avoidance keeps [avoidance].separation_m from the drones
    # it hears broadcast (needs avoidance = true); rid_checks: a track is believed only once the observer's
    # checks (zuav.remoteid.detect) have had their window of frames and flagged nothing
    rid_separation: bool = False
    rid_checks: bool = False
    # cameras fitted ([cameras]): "down" (the optical-flow imager, looking along the body's -z axis) and
    # "front" (along the nose); their images are published as foxglove.RawImage (zuav.models.sensors.camera)
    cameras: list[Literal["down", "front"]] = []


class AvoidanceSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[avoidance]``: the motion-primitive planner's obstacle and separation checks (zuav.models.avoidance)."""

    clearance_m: float = 2.0  # [D] closest a planned leg may come to an obstacle (PX4 CP_DIST's role; 2 m = the
    #   airframe's 0.4 m plus the tracking error at 5 m/s in light wind, about 1 m, with margin)
    separation_m: float = 4.0  # [D] closest a planned leg may come to another drone's predicted position
    horizon_s: float = 4.0  # [D] how far ahead the current leg is checked: a stop from MPC_XY_CRUISE at MPC_ACC_HOR
    #   takes 5 / 3 = 1.7 s plus the jerk ramp (MPC_JERK_AUTO)
    rate_hz: float = 5.0  # [D] replanning rate (a lidar scan at 10 Hz, every other scan)
    # "planner": candidate motion primitives that keep clear (zuav.models.avoidance); "seed-deflector": the
    # seed paper's push of the first colliding look-ahead pose by sign(p - o) / max(|p - o|, r) per axis,
    # then on to the goal (seed-repo-review.md §5), kept as the baseline to compare with
    method: Literal["planner", "seed-deflector"] = "planner"


class LidarSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[lidar]``: the 2-D scanning lidar (zuav.models.sensors.lidar), reported as PX4's obstacle_distance."""

    range_m: float = 25.0  # a 2-D time-of-flight scanner of the RPLIDAR S1 class: 25 m range (white targets)
    noise_m: float = 0.03  # its +-3 cm accuracy, taken as 1 sigma [D]
    fov_deg: float = 360.0  # a full turn; less: centred on the nose
    bins: int = 72  # PX4 obstacle_distance: 72 bins of 5 degrees (each the nearest return in it)
    rate_hz: float = 10.0  # the S1's 10 Hz scan rate


class CameraSpec(msgspec.Struct, forbid_unknown_fields=True):
    """One camera of ``[cameras]`` (zuav.models.sensors.camera): its image size, horizontal field of view,
    frame rate and whether it sees colour."""

    width: int
    height: int
    fov_deg: float
    rate_hz: float
    color: bool
    noise: float = 0.01  # [D] per-pixel read and shot noise, 1 sigma as a fraction of full scale (1 % of a
    #   small CMOS sensor's full well at mid-grey, ~ 2.5 counts of 8 bits)


def _down_camera() -> CameraSpec:
    # the optical-flow imager of a PixArt PMW3901 module (datasheet: 35 x 35 pixels, 42 degrees field of view),
    # read at the flow sensor's 50 Hz (FlowParams.rate_hz); monochrome, as the sensor is
    return CameraSpec(width=35, height=35, fov_deg=42.0, rate_hz=50.0, color=False)


def _front_camera() -> CameraSpec:
    # [D] a forward view for the operator and the live view: 160 x 120 colour at 90 degrees and 5 frames/s
    # (a 640 x 480 FPV camera binned 4 x 4: enough to see obstacles, cheap enough to publish at 5 Hz)
    return CameraSpec(width=160, height=120, fov_deg=90.0, rate_hz=5.0, color=True)


class CamerasSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[cameras]``: the cameras vehicles fit (``cameras = ["down", "front"]`` on a vehicle), and whether the
    optical-flow sensor computes its flow from the downward camera's images (``flow_from_images``: camera
    attacks then act through the image, a laser's glare and a projected pattern's texture) instead of from
    the closed-form model of zuav.models.sensors.rangefinder."""

    down: CameraSpec = msgspec.field(default_factory=_down_camera)
    front: CameraSpec = msgspec.field(default_factory=_front_camera)
    flow_from_images: bool = False


class NetSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[net]``: the inter-UAV radio (zuav.models.swarm), the MAVLink link's physics (zuav.mavlink.link)."""

    rate_hz: float = 5.0  # [D] position broadcasts per second (every 5th lockstep step at 25 Hz)
    center_hz: float = 2.44e9  # 2.4 GHz ISM band
    bandwidth_hz: float = 1.0e6  # nRF52840-class 1 Mbit/s GFSK radio: ~ the bit rate
    bitrate_bps: float = 1.0e6  # nRF52840 product specification: 1 Mbit/s (BLE 1M PHY)
    tx_power_dbm: float = 0.0  # nRF52840 0 dBm default (up to +8 dBm)
    antenna_gain_dbi: float = 2.15  # half-wave dipole
    noise_figure_db: float = 6.0  # [D] a low-cost transceiver front end (as the SiK link)
    base_latency_s: float = 0.002  # [D] radio stack processing
    extra_loss: float = 0.0  # probability of losing a packet besides the physics
    max_age_s: float = 1.0  # [D] a neighbour not heard for this long is forgotten


class FlockSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[flock]``: the flocking controller (zuav.models.swarm): Vásárhelyi et al., Science Robotics 2018,
    migration + repulsion + velocity alignment (friction) with an Olfati-Saber (IEEE TAC 2006) cohesion
    term toward the neighbours' centre beyond cohesion_m. The distances are [D] for drones 5-15 m apart."""

    speed_m_s: float = 3.0  # v_flock: migration speed toward the current waypoint
    max_speed_m_s: float = 5.0  # v_max (PX4 MPC_XY_CRUISE)
    repulsion_m: float = 8.0  # r0_rep: neighbours closer than this push away
    repulsion_gain: float = 0.8  # p_rep [1/s]: m/s of push per metre inside repulsion_m
    friction_m: float = 15.0  # neighbours within this range align velocities
    friction_gain: float = 0.2  # C_frict: fraction of the velocity difference taken per tick
    cohesion_m: float = 15.0  # beyond this from the neighbours' centre, pull toward it
    cohesion_gain: float = 0.1  # p_att [1/s]
    goal_radius_m: float = 6.0  # the flock's waypoint reached when the vehicle is this close to it
    # every member's check_shared unless a vehicle sets its own (a campaign varies the flock's)
    check_shared: bool = False


class Buildings(msgspec.Struct, forbid_unknown_fields=True):
    """``[[buildings]]``: building footprints from a GeoJSON file (Polygon or MultiPolygon features, WGS84
    lon/lat), each an obstacle of shape "prism" from the ground to its height."""

    geojson: str  # path, relative to the scenario file
    height_property: str = "height"  # the feature property that holds its height above the ground [m]
    default_height_m: float = 10.0  # for features without it
    id_property: str = "id"  # the property that names it (obstacle/<id>); default its index


class AtmosphereSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[atmosphere]``: the air sound crosses (zuav.models.propagation.Atmosphere; ISO 9613-1)."""

    temperature_c: float = 20.0
    humidity_pct: float = 50.0  # relative
    pressure_kpa: float = 101.325
    sound_absorption: bool = True  # false: spherical spreading alone
    # how a terrestrial emitter's GNSS-band signal reaches a receiver: free space, or the direct ray plus the
    # flat ground's reflection (zuav.models.propagation.received_power_dbm)
    rf_propagation: Literal["free-space", "two-ray"] = "free-space"


class TerrainSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[terrain]``: the ground's height, a grid of posts (zuav.models.scene.Terrain): heights_m[j][i] is
    the height (ENU m) at x = x0 + i * spacing_m, y = y0 + j * spacing_m, rows from south to north;
    bilinear between posts, the edge held beyond the grid. Without it the ground is the plane z = 0."""

    heights_m: list[list[float]] = []  # the grid inline, or:
    file: str = ""  # a CSV of the same rows (south first) or a .npy array, relative to the scenario file
    spacing_m: float = 10.0  # between posts, east and north
    origin_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0])  # [x0, y0] of heights_m[0][0]


MAX_TERRAIN_POSTS = 1_000_000  # [D] 8 MB of heights in every process
TERRAIN_HEIGHT_M = (-500.0, 9000.0)  # [D] from below the Dead Sea shore (-430 m) to above Everest (8849 m)


class GeofenceSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[geofence]``, relative to each vehicle's start (zuav.models.commands.Geofence)."""

    max_horizontal_m: float = 1000.0  # like PX4 GF_MAX_HOR_DIST (PX4's default 0 = off)
    max_altitude_m: float = 120.0  # like PX4 GF_MAX_VER_DIST; 120 m AGL, the EU/US open-category ceiling
    min_altitude_m: float = 1.0  # [D]
    max_waypoints: int = 500  # [D]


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
    sensor: Literal["imu", "gnss", "baro", "mag", "range", "flow", "imu2"]
    mode: Literal["off", "stuck", "offset", "noise", "delay", "intermittent", "garbage", "wrong", "slow"]
    start_s: float = 0.0
    stop_s: float = 1e12
    value: list[float] = msgspec.field(default_factory=lambda: [0.0])  # offset or noise sigma, per component
    delay_samples: int = 0
    drop_probability: float = 0.0
    every_samples: int = 1  # slow: one sample delivered in so many


class Region(msgspec.Struct, forbid_unknown_fields=True):
    """A region on the ground (ENU x, y): a circle (center, radius_m) or a polygon; with altitudes."""

    center: list[float] = []  # [x, y] m
    radius_m: float = 0.0
    polygon: list[list[float]] = []  # [[x, y], ...] m, at least 3 corners
    min_alt_m: float = -1e4
    max_alt_m: float = 1e4


class Activation(msgspec.Struct, forbid_unknown_fields=True):
    """When an attacker is on (zuav.attacks.activation): each condition that is set must hold
    (``combine = "all"``) or one of them (``"any"``); a duty cycle then gates the result."""

    windows: list[list[float]] = []  # [[start_s, stop_s], ...]: time-based
    region: Region | None = None  # location-based: a target inside it
    within_m: float = 0.0  # location-based: a target within this distance of the attacker (0: unset)
    user: bool = False  # user-controlled: on/off from `zuav attack ID on|off` or attack/<id>/control
    enabled: bool = False  # the user's switch at the start
    script: list[list[float]] = []  # [[t_s, 1 | 0], ...]: the user's switching, scripted (any runtime)
    combine: Literal["all", "any"] = "all"
    duty_period_s: float = 0.0  # intermittent: on for duty_on_s of every duty_period_s (0: always)
    duty_on_s: float = 0.0


class Link(msgspec.Struct, forbid_unknown_fields=True):
    """The telemetry radio between each vehicle and the ground station (zuav.mavlink.link)."""

    band: Literal["900mhz", "2.4ghz"] = "900mhz"  # SiK radios: 915 MHz; ESP/Wi-Fi bridges: 2.4 GHz
    tx_power_dbm: float = 20.0  # SiK radio, 100 mW
    bitrate_bps: float = 64_000.0  # SiK AIR_SPEED default
    extra_loss: float = 0.0  # frame loss besides the physics
    base_latency_s: float = 0.005


class Mavlink(msgspec.Struct, forbid_unknown_fields=True):
    """MAVLink 2 for every vehicle (``[mavlink]``): a PX4-style endpoint per vehicle, a ground link that
    carries frames through the radio model to UDP ports on ``host``: API clients (MAVSDK) at
    api_port + instance, QGroundControl/MAVProxy at gcs_port (each vehicle sends there from its own
    port), and a TCP server at tcp_port + instance (0: none). The instance is the vehicle's position in
    [[vehicles]], as ``px4 -i``."""

    enabled: bool = False
    host: str = "127.0.0.1"
    api_port: int = 14540
    gcs_port: int = 14550
    tcp_port: int = 5760
    ground_pos: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 1.5])  # ENU m: the ground antenna
    signing: Literal["off", "accept-unsigned", "strict", "misconfigured"] = "off"
    key_hex: str = ""  # 64 hex digits (or key_file, relative to the scenario)
    key_file: str = ""
    dll_action: int = 0  # PX4 NAV_DLL_ACT on data link loss: 0 off, 1 hold, 2 return, 3 land
    dl_loss_s: int = 10  # PX4 COM_DL_LOSS_T
    # the ground station beats at 1 Hz as QGroundControl does (MAV_TYPE_GCS, 255/190) even with no
    # client attached, so the data link failsafe can be studied in a scripted run
    gcs_heartbeat: bool = False
    hil_port: int = 4560  # PX4 SITL connects to TCP hil_port + instance (simulator_mavlink -c)
    json_port: int = 9002  # ArduPilot SITL sends servo packets to UDP json_port + instance (--model JSON)
    link: Link = msgspec.field(default_factory=Link)


class Obstacle(msgspec.Struct, forbid_unknown_fields=True):
    """An obstacle in the world (``[[obstacles]]``): a vertical cylinder, a box (a rectangle rotated by its
    yaw, from its base to its top) or a sphere, standing or moving along a scripted path. The referee
    (zuav.models.referee) records a vehicle that touches it as crashed; Remote ID observers' obstacle-aware
    predictor knows the cylinders."""

    center: list[float]  # ENU m: [x, y] of a cylinder's or box's vertical axis, [x, y, z] of a sphere
    shape: Literal["cylinder", "box", "sphere", "prism"] = "cylinder"
    radius_m: float = 0.0  # cylinder, sphere
    size_m: list[float] = []  # box: [along its x, along its y] before the yaw
    yaw_deg: float = 0.0  # box: its x axis, counter-clockwise from east
    height_m: float = 0.0  # cylinder, box: its top above the ground
    base_m: float = 0.0  # cylinder, box: its bottom above the ground
    # moving: [[t_s, x, y], ...] (or [t_s, x, y, z] for a sphere) its centre, linear in between, held at the ends
    path: list[list[float]] = []
    id: str = ""  # the name collisions give it (obstacle/<id>; default its index)
    footprint: list[list[float]] = []  # prism: its footprint polygon [[x, y], ...] ENU m relative to center
    # in the vehicles' map (avoidance plans around it without seeing it); default: standing ones are, moving
    # ones are not (the lidar must see them)
    mapped: bool | None = None


class Referee(msgspec.Struct, forbid_unknown_fields=True):
    """``[referee]``: how outcomes are judged (zuav.models.referee)."""

    airframe_radius_m: float = 0.4  # the body's radius for collisions (zuav.models.referee.AIRFRAME_RADIUS_M)
    near_miss_m: float = 10.0  # closer than this to another vehicle is a near miss (NEAR_MISS_M)


class Observer(msgspec.Struct, forbid_unknown_fields=True):
    """A Remote ID observer (``[[observers]]``): receivers at fixed positions that hear, decode and track."""

    id: str
    receivers: list[list[float]]  # ENU m, one per receiver
    # the receivers' clocks are synchronised (GNSS-disciplined) and time each frame's arrival with this
    # standard deviation [ns]: the observer then checks the arrival-time differences (zuav.remoteid.detect
    # "tdoa"); None: no timing
    tdoa_sigma_ns: float | None = None


class Attacker(msgspec.Struct, forbid_unknown_fields=True):
    """An attacker in the world (``[[attackers]]``): an emitter plus a strategy (zuav.attacks)."""

    id: str
    kind: Literal["jammer", "gnss-spoof", "acoustic", "optical-pattern", "laser", "rid-spoof", "mavlink", "net-inject",
                  "mag-spoof", "lidar-spoof", "range-spoof"]
    pos: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])  # ENU m
    path: list[list[float]] = []  # moving: [[t_s, x, y, z], ...], linear in between, held at the ends
    activation: Activation = msgspec.field(default_factory=Activation)
    targets: list[int] = []  # vehicles it observes and aims at (closed loop, location); [] = every vehicle
    # what the attacker knows of its targets: "measured" through a tracker (radar, camera) with the noise
    # and latency below; "perfect": their true positions and velocities with no delay (the worst case for
    # a defender, and unrealistic: Tanil et al., IEEE TAES 54(1), 2018), noise and latency then unused
    tracker: Literal["measured", "perfect"] = "measured"
    # [D] 1 m: a drone-detection radar's ~0.5 deg of angle accuracy at ~100 m, or a camera tracker's
    # pixel at that range; the noise is white per attacker step
    tracker_sigma_m: float = 1.0
    # [D] 0.1 s: one update of a 10 Hz tracker; the view is that old (not extrapolated): a counterfeit lags
    tracker_latency_s: float = 0.1
    # rf
    eirp_dbm: float = 30.0  # transmit power plus antenna gain
    band: Literal["gnss-l1", "2.4ghz", "900mhz"] = "gnss-l1"
    waveform: Literal["cw", "matched", "broadband", "chirp"] = "broadband"  # jammer
    sweep_mhz: float = 15.0  # jammer, chirp: the band it sweeps (zuav.models.propagation.chirp_q)
    # gnss-spoof: how the offset evolves from the attack's onset (zuav.attacks.gnss)
    strategy: Literal["step", "ramp", "track", "meacon", "time"] = "step"
    offset_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])  # step: the offset; ramp: limit
    speed_m_s: float = 1.0  # ramp / track: the offset's rate limit
    accel_m_s2: float = 0.1  # ramp / track: its acceleration limit (the stealth cap, ~ << EKF2_ABL_LIM)
    target_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])  # track: where to take it
    delay_s: float = 0.0  # meacon: replay delay
    time_offset_s: float = 0.0  # time: the receiver clock error at onset
    time_drift: float = 0.0  # time: its growth, s per s
    multi: Literal["transmitter", "per-victim"] = "transmitter"  # several victims: one fake position, or each its own
    consistent_velocity: bool = True  # spoofed velocity = the offset's rate
    spoof_eph_m: float = 0.0  # accuracy the counterfeit claims (0: none)
    # gnss-spoof power control (Humphreys et al., "Assessing the spoofing threat", ION GNSS 2008: the
    # receiver-spoofer holds its counterfeit a few dB above the authentic signal): with a margin, the
    # transmit power each step is what puts the counterfeit that many dB above the sky at its target (the
    # nearest one it tracks, as its tracker sees it), never more than eirp_dbm. None: a fixed eirp_dbm
    power_margin_db: float | None = None
    # acoustic
    spl_1m_db: float = 130.0
    freq_hz: float = 27_000.0
    acoustic_mode: Literal["dos", "switching", "side-swing"] = "dos"  # Son et al. 2015; Tu et al. 2018
    swing_asymmetry: float = 0.5  # side-swing: the negative half-cycles' relative amplitude
    # mag-spoof: a coil (an electromagnet) beside the vehicles' way, its dipole moment ENU A m^2
    # (zuav.models.propagation.dipole_field_t: the field falls as 1 / r^3)
    moment_am2: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    # lidar-spoof (Cao et al., CCS 2019; removal: Cao et al., USENIX Security 2023): pulses at the victims'
    # scanning lidar from pos, within reach_m, timed to theirs: false returns standoff_m in front of it (a
    # phantom that stands still there), or the true ones blanked, in the bins within width_deg of its
    # bearing (zuav.models.sensors.lidar)
    lidar_mode: Literal["inject", "remove"] = "inject"
    standoff_m: float = 5.0
    width_deg: float = 8.0  # the ~8 deg of azimuth Cao et al.'s injected points spanned
    reach_m: float = 30.0  # [D] how far its pulses stay strong enough to be taken for echoes
    # range-spoof (the downward rangefinder: Cao et al.'s relay and injection, CCS 2019, on a single-beam ToF
    # sensor): pulses lit on a ground disc of radius_m around pos, which the rangefinder's receiver takes when
    # its field of view's footprint overlaps the disc (zuav.models.sensors.rangefinder), within reach_m: the
    # distance it reports moves by range_offset_m (> 0: its pulse relayed late, farther; < 0: injected ahead
    # of its echo, nearer), reached from the onset at speed_m_s
    range_offset_m: float = 2.0
    # optical
    power_w: float = 0.005  # laser
    divergence_rad: float = 1e-3
    pattern_vel_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    radius_m: float = 3.0  # pattern; rid-spoof: the radius around target_enu the ghosts start in
    # net-inject: forged broadcasts on the inter-UAV network under targets[0]'s id (zuav.models.swarm: nothing
    # authenticates them): "inject" its tracked position plus offset_enu, "replay" its tracked state delay_s
    # ago; sent every lockstep step from pos/path with eirp_dbm on the [net] radio's band
    net_mode: Literal["inject", "replay"] = "inject"
    # rid-spoof: ghost drones broadcast from this one emitter (zuav.attacks.rid_spoof)
    ghosts: int = 16
    ghost_motion: Literal["random-walk", "loiter", "replay"] = "random-walk"  # replay: targets[0]'s track, delay_s late
    ghost_ids: Literal["random", "session", "clone"] = "random"
    # replay: each ghost at the copied track plus its own offset [[e, n, u], ...] (one per ghost; default
    # random within radius_m of target_enu): a ghost that keeps beside its victim herds it
    ghost_offsets_enu: list[list[float]] = []
    clone_of: int = 0  # clone: the vehicle whose UAS ID the ghosts use
    rid_transport: Literal["bt4", "bt5", "wifi-beacon", "wifi-nan"] = "wifi-beacon"
    # mavlink (zuav.attacks.mavlink): what it does on the telemetry radio link of its targets
    mavlink_attack: Literal["inject", "replay", "eavesdrop", "mitm", "flood"] = "inject"  # mitm: eirp_dbm is its relay's
    inject: Literal["disarm", "land", "rtl", "hold", "mission", "param", "takeoff"] = "disarm"  # inject: the forged command
    spoof_sysid: int = 255  # inject/flood: the ground station it pretends to be (QGC and MAVProxy use 255)
    rate_hz: float = 1.0  # inject: resends per second while active; flood: frames per second
    param_name: str = "MPC_XY_CRUISE"  # inject = "param"
    param_value: float = 12.0
    mitm_offset_enu: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])  # mitm: moves mission items


ATTACKER_MEDIUM = {"jammer": "rf", "gnss-spoof": "rf", "acoustic": "acoustic", "optical-pattern": "optical",
                   "laser": "optical", "rid-spoof": "rid", "mavlink": "link", "net-inject": "net",
                   "mag-spoof": "magnetic", "lidar-spoof": "optical", "range-spoof": "optical"}
BAND_HZ = {"gnss-l1": (1575.42e6, 2.046e6), "2.4ghz": (2.44e9, 80e6), "900mhz": (915e6, 26e6)}


def turbulence_w20(scn: "Scenario") -> float:
    t = scn.turbulence
    return TURBULENCE_W20_M_S[t] if isinstance(t, str) else float(t)


class DetectorsSpec(msgspec.Struct, forbid_unknown_fields=True):
    """``[detectors]``: each detector's threshold, window and persistence (zuav.models.detectors). A
    field left out takes the named profile's value: ``profile = "default"`` is DetectorParams, calibrated
    on nominal flights (zuav calibrate; docs/architecture.md), ``"assumed"`` the thresholds before that."""

    profile: str = "default"
    nis_window: int | None = None  # GNSS epochs summed
    nis_alpha: float | None = None  # false-alarm probability per window
    nis_threshold: float | None = None  # the windowed NIS threshold itself (instead of nis_alpha's chi^2 quantile)
    cusum_kappa: float | None = None
    cusum_h: float | None = None
    cn0_drop_db: float | None = None
    cn0_rise_db: float | None = None
    gnss_imu_z: float | None = None
    gnss_flow_tau_s: float | None = None
    gnss_flow_bound_m_s: float | None = None
    baro_gnss_tau_s: float | None = None
    baro_gnss_bound_m: float | None = None
    range_gnss_tau_s: float | None = None
    range_gnss_bound_m: float | None = None
    time_jump_s: float | None = None
    time_drift_s: float | None = None


# named profiles: "default" is DetectorParams (calibrated by zuav calibrate on nominal flights,
# docs/architecture.md); "assumed" the thresholds set by assumption before that (#8), for older results
DETECTOR_PROFILES = {"default": {}, "assumed": {"cusum_h": 40.0, "gnss_imu_z": 4.0, "gnss_flow_bound_m_s": 0.3,
                                                "nis_threshold": None}}
# [D] what a threshold may be: outside these, a detector never or always fires
DETECTOR_BOUNDS = {"nis_window": (1, 1000), "nis_alpha": (1e-15, 0.5), "nis_threshold": (1e-3, 1e9), "cusum_kappa": (0.0, 10.0),
                   "cusum_h": (1e-3, 1e6), "cn0_drop_db": (0.1, 60.0), "cn0_rise_db": (0.1, 60.0),
                   "gnss_imu_z": (0.1, 100.0), "gnss_flow_tau_s": (0.01, 100.0), "gnss_flow_bound_m_s": (1e-3, 100.0), "baro_gnss_tau_s": (0.01, 100.0), "baro_gnss_bound_m": (1e-3, 1e3),
                   "range_gnss_tau_s": (0.01, 100.0), "range_gnss_bound_m": (1e-3, 1e3),
                   "time_jump_s": (1e-9, 1e3), "time_drift_s": (1e-9, 1e6)}


def detector_params(spec: DetectorsSpec):
    """The DetectorParams a scenario's [detectors] asks for."""
    from zuav.models.detectors import DetectorParams

    kw = dict(DETECTOR_PROFILES.get(spec.profile, {}))
    kw.update({k: getattr(spec, k) for k in DETECTOR_BOUNDS if getattr(spec, k) is not None})
    return DetectorParams(**kw)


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
    # the mean wind near the ground: "log" slows it (and its gusts) below 20 ft by MIL-F-8785C's log law,
    # "uniform" keeps it down to the ground (zuav.models.wind)
    wind_profile: str = "log"
    geofence: GeofenceSpec = msgspec.field(default_factory=GeofenceSpec)
    emitters: list[Emitter] = []
    attackers: list[Attacker] = []
    observers: list[Observer] = []
    obstacles: list[Obstacle] = []
    buildings: list[Buildings] = []
    terrain: TerrainSpec = msgspec.field(default_factory=TerrainSpec)
    atmosphere: AtmosphereSpec = msgspec.field(default_factory=AtmosphereSpec)
    avoidance: AvoidanceSpec = msgspec.field(default_factory=AvoidanceSpec)
    lidar: LidarSpec = msgspec.field(default_factory=LidarSpec)
    cameras: CamerasSpec = msgspec.field(default_factory=CamerasSpec)
    net: NetSpec = msgspec.field(default_factory=NetSpec)
    flock: FlockSpec = msgspec.field(default_factory=FlockSpec)
    referee: Referee = msgspec.field(default_factory=Referee)
    faults: list[Fault] = []
    mavlink: Mavlink = msgspec.field(default_factory=Mavlink)
    detectors: DetectorsSpec = msgspec.field(default_factory=DetectorsSpec)
    source: str = ""  # where it was loaded from (not a TOML field users set)


_NAME = re.compile(r"^[A-Za-z0-9_-]+$")

# Bounds a scenario must stay inside ([D]: what one machine can run, and what is physical)
MAX_DURATION_S = 86_400.0  # one day of simulated time
MAX_VEHICLES = 10_000
MAX_MEMORY_BYTES = 8 * 2**30  # the batch runtime's time series and vehicle state
BYTES_PER_VEHICLE = 40_000  # the stack's state per vehicle (noise buffers, fault memory, covariance)
BYTES_PER_SAMPLE = 820  # one vehicle's row of every time-series field
MAX_COORDINATE_M = 100_000.0  # ENU positions (the local tangent plane is good to ~100 km)
MAX_WIND_M_S = 50.0
MAX_SEED = 2**63 - 1  # numpy's SeedSequence takes non-negative integers
MAX_FAULT_VALUE = 1e6  # [D] a fault's offset or noise, in its sensor's unit (Pa, m/s^2, rad/s, gauss, m): far
                       # beyond any sensor's range, and far below what would overflow the models (1e300 did)


def _non_finite(obj, path: str = ""):
    """The first field (path) of a decoded scenario holding a NaN or an infinity, or None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else path
    if isinstance(obj, list):
        for i, x in enumerate(obj):
            bad = _non_finite(x, f"{path}[{i}]")
            if bad is not None:
                return bad
    if isinstance(obj, msgspec.Struct):
        for f in obj.__struct_fields__:
            bad = _non_finite(getattr(obj, f), f"{path}.{f}" if path else f)
            if bad is not None:
                return bad
    return None


def memory_estimate_bytes(scn: "Scenario") -> int:
    """What the batch runtime will hold for this scenario (state plus the time series)."""
    samples = int(scn.duration_s * scn.timing.log_hz) + 1
    return len(scn.vehicles) * (BYTES_PER_VEHICLE + samples * BYTES_PER_SAMPLE)


def check_seed(seed: int, fail) -> None:
    if not 0 <= seed <= MAX_SEED:
        fail("seed", f"{seed} must be an integer in 0..2**63-1")


def _check(scn: Scenario, where: str) -> None:
    def fail(field: str, msg: str):
        raise ScenarioError(f"{where}: {field}: {msg}")

    bad = _non_finite(scn)
    if bad is not None:
        fail(bad, "must be a finite number (not nan or inf)")
    if not _NAME.match(scn.name):
        fail("name", f"{scn.name!r} must use only letters, digits, '_' and '-' (it becomes a bus key)")
    check_seed(scn.seed, fail)
    if not 0 < scn.duration_s <= MAX_DURATION_S:
        fail("duration_s", f"must be in (0, {MAX_DURATION_S:.0f}] s, got {scn.duration_s}")
    o = scn.origin
    if not -90.0 <= o.lat_deg <= 90.0:
        fail("origin.lat_deg", f"{o.lat_deg} is not a latitude (-90..90)")
    if not -180.0 <= o.lon_deg <= 180.0:
        fail("origin.lon_deg", f"{o.lon_deg} is not a longitude (-180..180)")
    if not -500.0 <= o.alt_m <= 9000.0:
        fail("origin.alt_m", f"{o.alt_m} m is outside -500..9000 m (the barometer's standard atmosphere)")
    t = scn.timing
    if not 50 <= t.physics_hz <= 2000:
        fail("timing.physics_hz", f"{t.physics_hz} Hz must be in 50..2000")
    for fld in ("autopilot_hz", "log_hz"):
        rate = getattr(t, fld)
        if rate <= 0 or t.physics_hz % rate:
            fail(f"timing.{fld}", f"{rate} Hz must be positive and divide timing.physics_hz = {t.physics_hz}")
    if t.physics_hz <= 0 or t.physics_hz % 50:
        fail("timing.physics_hz", f"{t.physics_hz} Hz must be a positive multiple of 50 (sensor rates divide it)")
    if len(scn.wind) != 3:
        fail("wind", f"expected [east, north, up] in m/s, got {len(scn.wind)} values")
    if math.hypot(*scn.wind) > MAX_WIND_M_S:
        fail("wind", f"{math.hypot(*scn.wind):.1f} m/s is beyond {MAX_WIND_M_S:.0f} m/s")
    g = scn.geofence
    if not 0 < g.max_horizontal_m <= MAX_COORDINATE_M:
        fail("geofence.max_horizontal_m", f"must be in (0, {MAX_COORDINATE_M:.0f}] m")
    if not 0 <= g.min_altitude_m < g.max_altitude_m <= 10_000.0:
        fail("geofence", "needs 0 <= min_altitude_m < max_altitude_m <= 10000 m")
    if not 1 <= g.max_waypoints <= 100_000:
        fail("geofence.max_waypoints", "must be in 1..100000")
    if scn.wind_profile not in WIND_PROFILES:
        fail("wind_profile", f"{scn.wind_profile!r}: expected one of {', '.join(WIND_PROFILES)}")
    if isinstance(scn.turbulence, str) and scn.turbulence not in TURBULENCE_W20_M_S:
        fail("turbulence", f"{scn.turbulence!r}: expected one of {', '.join(TURBULENCE_W20_M_S)} or W20 in m/s")
    if not isinstance(scn.turbulence, str) and not 0.0 <= scn.turbulence <= 40.0:
        fail("turbulence", f"W20 = {scn.turbulence} m/s must be in [0, 40]")
    if not scn.vehicles:
        fail("vehicles", "a scenario needs at least one [[vehicles]] entry")
    if len(scn.vehicles) > MAX_VEHICLES:
        fail("vehicles", f"{len(scn.vehicles)} vehicles; at most {MAX_VEHICLES}")
    need = memory_estimate_bytes(scn)
    if need > MAX_MEMORY_BYTES:
        fail("duration_s", f"{len(scn.vehicles)} vehicles for {scn.duration_s:g} s at timing.log_hz = {t.log_hz} "
                           f"need about {need / 2**30:.1f} GiB (limit {MAX_MEMORY_BYTES / 2**30:.0f} GiB); "
                           "shorten the run, lower log_hz or split the vehicles")
    a = scn.atmosphere
    if not -20.0 <= a.temperature_c <= 50.0:  # where ISO 9613-1 states its equations hold
        fail("atmosphere.temperature_c", f"{a.temperature_c} degC must be in [-20, 50] (ISO 9613-1)")
    if not 0.0 <= a.humidity_pct <= 100.0:
        fail("atmosphere.humidity_pct", f"{a.humidity_pct} % must be in [0, 100]")
    if not 50.0 <= a.pressure_kpa <= 110.0:  # ISO 9613-1 states it up to 200 kPa; 50 kPa is ~5.5 km up
        fail("atmosphere.pressure_kpa", f"{a.pressure_kpa} kPa must be in [50, 110]")
    ground = _check_terrain(scn, fail)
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
        if ground is not None:  # parked on the terrain: z = 0 (or the terrain's height there) says so
            h = ground.height(v.start[0], v.start[1])
            if v.start[2] != 0.0 and abs(v.start[2] - h) > 0.01:
                fail(f"{here}.start", f"z = {v.start[2]}: with a [terrain] a vehicle starts parked on it; give "
                                      f"z = 0 (the terrain there is {h:.2f} m)")
            v.start[2] = h
        elif v.start[2] < 0:
            fail(f"{here}.start", f"z = {v.start[2]} is below the ground (z >= 0)")
        if max(abs(v.start[0]), abs(v.start[1])) > MAX_COORDINATE_M or v.start[2] > g.max_altitude_m:
            fail(f"{here}.start", f"{v.start} is outside the world ({MAX_COORDINATE_M:.0f} m, "
                                  f"geofence.max_altitude_m = {g.max_altitude_m:.0f} m)")
        if not 0.0 <= v.takeoff_time_s <= 1e12:
            fail(f"{here}.takeoff_time_s", f"{v.takeoff_time_s} s must be >= 0 (a large value: never)")
        if not -360.0 <= v.yaw_deg <= 360.0:
            fail(f"{here}.yaw_deg", f"{v.yaw_deg} must be in -360..360 deg")
        if len(v.mission) > g.max_waypoints:
            fail(f"{here}.mission", f"{len(v.mission)} waypoints; at most geofence.max_waypoints = {g.max_waypoints}")
        for j, wp in enumerate(v.mission):
            if len(wp) != 3:
                fail(f"{here}.mission[{j}]", f"expected [x, y, z] in metres ENU, got {len(wp)} values")
            if ground is None and wp[2] <= 0:
                fail(f"{here}.mission[{j}]", f"altitude {wp[2]} m must be above the ground")
            if math.hypot(wp[0] - v.start[0], wp[1] - v.start[1]) > g.max_horizontal_m:
                fail(f"{here}.mission[{j}]", f"{wp} is beyond the geofence, {g.max_horizontal_m:.0f} m from the start")
            if not g.min_altitude_m <= wp[2] <= g.max_altitude_m:
                fail(f"{here}.mission[{j}]", f"altitude {wp[2]} m is outside the geofence "
                                             f"({g.min_altitude_m:g}..{g.max_altitude_m:g} m)")
            if ground is not None and wp[2] <= (h := ground.height(wp[0], wp[1])):
                fail(f"{here}.mission[{j}]", f"{wp} is {h - wp[2]:.1f} m below the terrain there ({h:.1f} m); "
                                             "waypoint altitudes are ENU, above the origin")
        if v.takeoff_alt_m is not None and not g.min_altitude_m <= v.takeoff_alt_m <= g.max_altitude_m:
            fail(f"{here}.takeoff_alt_m", f"{v.takeoff_alt_m} m must be above the ground and inside the geofence "
                                          f"({g.min_altitude_m:g}..{g.max_altitude_m:g} m)")
    for i, ob in enumerate(scn.obstacles):
        _check_obstacle(ob, f"obstacles[{i}]", fail)
    for i, b in enumerate(scn.buildings):
        scn.obstacles.extend(_buildings(scn, b, f"buildings[{i}]", fail))
    scn.buildings = []  # read once: they are obstacles now (a campaign's variants are built from this scenario)
    _check_seeing(scn, fail)
    r = scn.referee
    if not 0.01 <= r.airframe_radius_m <= 50.0:
        fail("referee.airframe_radius_m", f"{r.airframe_radius_m} m must be in [0.01, 50]")
    if not 0.0 <= r.near_miss_m <= 1e4:
        fail("referee.near_miss_m", f"{r.near_miss_m} m must be in [0, 10000]")
    _check_mavlink(scn, fail)
    _check_attacks(scn, fail)
    d = scn.detectors
    if d.profile not in DETECTOR_PROFILES:
        fail("detectors.profile", f"{d.profile!r}; expected one of {', '.join(DETECTOR_PROFILES)}")
    for k, (lo, hi) in DETECTOR_BOUNDS.items():
        v = getattr(d, k)
        if v is not None and not lo <= v <= hi:
            fail(f"detectors.{k}", f"{v} must be in [{lo:g}, {hi:g}]")


def enable_mavlink(scn: Scenario) -> None:
    """Turn the scenario's [mavlink] on (``zuav up`` does unless --no-mavlink), with the same checks."""
    scn.mavlink.enabled = True

    def fail(field: str, msg: str):
        raise ScenarioError(f"{scn.source or scn.name}: {field}: {msg} (MAVLink is on: zuav up --no-mavlink turns it off)")
    _check_mavlink(scn, fail)


def _check_mavlink(scn: Scenario, fail) -> None:
    mv = scn.mavlink
    for i, v in enumerate(scn.vehicles):
        if mv.enabled and v.id in (245, 255):
            fail(f"vehicles[{i}].id", f"{v.id} is a ground station's MAVLink id (245 MAVSDK, 255 QGC/MAVProxy)")
    n = len(scn.vehicles)
    if any(v.autopilot != "zuav" for v in scn.vehicles):
        for fld, base in (("hil_port", mv.hil_port), ("json_port", mv.json_port)):
            if not 1024 <= base <= 65535 - n:
                fail(f"mavlink.{fld}", f"{base}: must be in 1024..{65535 - n}")
    if not mv.enabled:
        return
    for fld, base in (("api_port", mv.api_port), ("gcs_port", mv.gcs_port), ("tcp_port", mv.tcp_port)):
        if not (fld == "tcp_port" and base == 0) and not 1024 <= base <= 65535 - n:
            fail(f"mavlink.{fld}", f"{base}: must be in 1024..{65535 - n} (0 turns tcp_port off)")
    import ipaddress

    try:
        if mv.host != "localhost":
            ipaddress.IPv4Address(mv.host)
    except ValueError:
        fail("mavlink.host", f"{mv.host!r} is not an IPv4 address (127.0.0.1 keeps the vehicles on this machine)")
    if mv.key_file:
        from zuav.mavlink.signing import load_key

        base = Path(scn.source).parent if scn.source and not scn.source.startswith("<") else Path(".")
        try:
            load_key(base / mv.key_file)
        except OSError as e:
            fail("mavlink.key_file", f"{base / mv.key_file}: cannot be read ({e.strerror})")
        except ValueError as e:
            fail("mavlink.key_file", str(e))
    if len(mv.ground_pos) != 3 or max(abs(x) for x in mv.ground_pos) > MAX_COORDINATE_M:
        fail("mavlink.ground_pos", f"expected [x, y, z] in metres ENU inside the world, got {mv.ground_pos}")
    if mv.dll_action not in (0, 1, 2, 3):
        fail("mavlink.dll_action", f"{mv.dll_action}: 0 off, 1 hold, 2 return, 3 land (PX4 NAV_DLL_ACT)")
    if not 5 <= mv.dl_loss_s <= 300:
        fail("mavlink.dl_loss_s", f"{mv.dl_loss_s} s must be in 5..300 (PX4 COM_DL_LOSS_T)")
    if mv.key_hex:
        try:
            if len(bytes.fromhex(mv.key_hex)) != 32:
                raise ValueError
        except ValueError:
            fail("mavlink.key_hex", "a signing key is 64 hex digits (32 bytes)")
    modes = {mv.signing} | {v.signing for v in scn.vehicles if v.signing is not None}
    if modes & {"accept-unsigned", "strict"} and not (mv.key_hex or mv.key_file):
        fail("mavlink.signing", "signing accept-unsigned or strict needs key_hex or key_file")
    ln = mv.link
    if not -30.0 <= ln.tx_power_dbm <= 36.0:
        fail("mavlink.link.tx_power_dbm", f"{ln.tx_power_dbm} dBm: a telemetry radio sends -30..36 dBm (4 W EIRP)")
    if not 1_000.0 <= ln.bitrate_bps <= 2e6:
        fail("mavlink.link.bitrate_bps", f"{ln.bitrate_bps}: must be in 1000..2e6 bit/s")
    if not 0.0 <= ln.extra_loss < 1.0:
        fail("mavlink.link.extra_loss", f"{ln.extra_loss}: a probability in [0, 1)")
    if not 0.0 <= ln.base_latency_s <= 5.0:
        fail("mavlink.link.base_latency_s", f"{ln.base_latency_s} s must be in [0, 5]")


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
        if max(abs(x) for x in e.pos) > MAX_COORDINATE_M:
            fail(f"{here}.pos", f"{e.pos} is outside the world ({MAX_COORDINATE_M:.0f} m)")
        # the same bounds the air messages carry (zuav.bus.messages), so every scenario emitter can be sent
        for fld, lo, hi in (("eirp_dbm", -1e9, 90.0), ("spl_1m_db", -1e9, 200.0), ("freq_hz", 0.0, 1e6),
                            ("power_w", 0.0, 1e5), ("radius_m", 0.0, 1e4), ("center_hz", 1.0, 1e11),
                            ("bandwidth_hz", 1.0, 1e10), ("divergence_rad", 1e-9, 3.2)):
            if not lo <= getattr(e, fld) <= hi:
                fail(f"{here}.{fld}", f"{getattr(e, fld)} must be in [{lo:g}, {hi:g}]")
        if max(abs(x) for x in e.spoof_pos_offset_enu) > 1e7 or max(
                abs(x) for x in (*e.spoof_vel_offset_enu, *e.pattern_vel_enu)) > 1e3:
            fail(f"{here}", "offsets beyond 1e7 m or velocities beyond 1e3 m/s")
        if not e.stop_s > e.start_s:
            fail(f"{here}.stop_s", f"must be after start_s = {e.start_s}")
    ids = {v.id for v in scn.vehicles}
    for i, a in enumerate(scn.attackers):
        _check_attacker(a, f"attackers[{i}]", names, ids, scn.duration_s, fail)
    for i, o in enumerate(scn.observers):
        here = f"observers[{i}]"
        if not _NAME.match(o.id) or o.id in names:
            fail(f"{here}.id", f"{o.id!r} must be a new id of letters, digits, '_' and '-'")
        names.add(o.id)
        if not 1 <= len(o.receivers) <= 100:
            fail(f"{here}.receivers", "needs 1..100 receivers, each [x, y, z]")
        for j, r in enumerate(o.receivers):
            if len(r) != 3 or max(abs(x) for x in r) > MAX_COORDINATE_M:
                fail(f"{here}.receivers[{j}]", f"expected [x, y, z] in metres ENU inside the world, got {r}")
        if o.tdoa_sigma_ns is not None and not (math.isfinite(o.tdoa_sigma_ns) and 0.1 <= o.tdoa_sigma_ns <= 1e5):
            fail(f"{here}.tdoa_sigma_ns", f"{o.tdoa_sigma_ns}: the receivers' timing noise, 0.1 ns to 100 us")
    for i, f in enumerate(scn.faults):
        here = f"faults[{i}]"
        if f.vehicle not in ids:
            fail(f"{here}.vehicle", f"no vehicle with id {f.vehicle}")
        if f.sensor == "imu2" and not any(v.redundant_imu for v in scn.vehicles if v.id == f.vehicle):
            fail(f"{here}.sensor", f"vehicle {f.vehicle} has no second IMU (set redundant_imu = true)")
        if len(f.value) not in (1, FAULT_DIMS[f.sensor]):
            fail(f"{here}.value", f"expected 1 or {FAULT_DIMS[f.sensor]} values for {f.sensor}, got {len(f.value)}")
        if not 0.0 <= f.drop_probability <= 1.0:
            fail(f"{here}.drop_probability", f"must be in [0, 1], got {f.drop_probability}")
        if not 0 <= f.delay_samples <= 64:
            fail(f"{here}.delay_samples", f"must be in 0..64, got {f.delay_samples}")
        if not 1 <= f.every_samples <= 10_000:
            fail(f"{here}.every_samples", f"must be in 1..10000, got {f.every_samples}")
        if max((abs(x) for x in f.value), default=0.0) > MAX_FAULT_VALUE:
            fail(f"{here}.value", f"{f.value}: a fault's value must be within +-{MAX_FAULT_VALUE:g} (its sensor's unit)")
        if not f.stop_s > f.start_s:
            fail(f"{here}.stop_s", f"must be after start_s = {f.start_s}")


def _check_seeing(scn: Scenario, fail) -> None:
    """[avoidance], [lidar], [net], [flock] and the vehicles' switches for them."""
    a, li, n, f = scn.avoidance, scn.lidar, scn.net, scn.flock
    for fld, lo, hi in (("clearance_m", 0.1, 100.0), ("separation_m", 0.1, 1000.0), ("horizon_s", 0.5, 60.0),
                        ("rate_hz", 0.5, 50.0)):
        if not lo <= getattr(a, fld) <= hi:
            fail(f"avoidance.{fld}", f"{getattr(a, fld)} must be in [{lo:g}, {hi:g}]")
    for fld, lo, hi in (("range_m", 0.5, 500.0), ("noise_m", 0.0, 10.0), ("fov_deg", 1.0, 360.0), ("rate_hz", 0.5, 100.0)):
        if not lo <= getattr(li, fld) <= hi:
            fail(f"lidar.{fld}", f"{getattr(li, fld)} must be in [{lo:g}, {hi:g}]")
    if not 1 <= li.bins <= 720:
        fail("lidar.bins", f"{li.bins} must be in 1..720")
    for mount in ("down", "front"):
        c = getattr(scn.cameras, mount)
        for fld, lo, hi in (("width", 8, 640), ("height", 8, 480), ("fov_deg", 5.0, 150.0), ("rate_hz", 0.1, 100.0),
                            ("noise", 0.0, 0.5)):
            if not lo <= getattr(c, fld) <= hi:
                fail(f"cameras.{mount}.{fld}", f"{getattr(c, fld)} must be in [{lo:g}, {hi:g}]")
    for v in scn.vehicles:
        if len(set(v.cameras)) != len(v.cameras):
            fail(f"vehicles[id={v.id}].cameras", f"{v.cameras} names a camera twice")
        if scn.cameras.flow_from_images and "down" not in v.cameras:
            fail(f"vehicles[id={v.id}].cameras", "cameras.flow_from_images computes the optical flow from the "
                                                 "downward camera: this vehicle needs cameras = [\"down\", ...]")
    for fld, lo, hi in (("rate_hz", 0.1, 50.0), ("center_hz", 1e6, 1e11), ("bandwidth_hz", 1e3, 1e9),
                        ("bitrate_bps", 1e3, 1e9), ("tx_power_dbm", -50.0, 40.0), ("antenna_gain_dbi", -20.0, 30.0),
                        ("noise_figure_db", 0.0, 30.0), ("base_latency_s", 0.0, 10.0), ("extra_loss", 0.0, 1.0),
                        ("max_age_s", 0.01, 60.0)):
        if not lo <= getattr(n, fld) <= hi:
            fail(f"net.{fld}", f"{getattr(n, fld)} must be in [{lo:g}, {hi:g}]")
    for fld in FlockSpec.__struct_fields__:
        if fld != "check_shared" and not 0.0 <= getattr(f, fld) <= 1000.0:
            fail(f"flock.{fld}", f"{getattr(f, fld)} must be in [0, 1000]")
    if not 0.0 < f.friction_gain <= 1.0:
        fail("flock.friction_gain", f"{f.friction_gain} must be in (0, 1] (a fraction per tick)")
    for i, v in enumerate(scn.vehicles):
        if v.rid_separation and not v.avoidance:
            fail(f"vehicles[{i}].rid_separation", f"vehicle {v.id} keeps away from what it hears with its avoidance: "
                                                   "set avoidance = true")
        if v.rid_checks and not v.rid_separation:
            fail(f"vehicles[{i}].rid_checks", f"vehicle {v.id} checks the Remote ID it hears: set rid_separation = true")
        if v.check_shared and not (v.net or v.flock):
            fail(f"vehicles[{i}].check_shared", f"vehicle {v.id} checks the positions it hears: set net = true")
        if v.flock and not v.mission:
            fail(f"vehicles[{i}].flock", "a flock flies its mission's waypoints: give it a mission")


def copy_scenario(source: str | Path, out_dir: str | Path) -> None:
    """Write the scenario file into out_dir as scenario.toml, with the files it names ([terrain] file,
    [[buildings]] geojson) beside it at the same relative paths, so the run can be repeated from there."""
    import shutil

    source, out = Path(source), Path(out_dir)
    text = source.read_text()
    (out / "scenario.toml").write_text(text)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    named = [raw.get("terrain", {}).get("file", "")] + [b.get("geojson", "") for b in raw.get("buildings", [])
                                                         if isinstance(b, dict)]
    for name in named:
        if not isinstance(name, str) or not name or Path(name).is_absolute() or ".." in Path(name).parts:
            continue  # an absolute path still works from anywhere; one above the scenario's folder is left
        src = source.parent / name
        if src.is_file():
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, out / name)


def _check_terrain(scn: Scenario, fail):
    """Read [terrain] (its file once, into heights_m) and check it; the Terrain, or None for flat ground."""
    tr = scn.terrain
    if tr.file:
        import numpy as np

        base = Path(scn.source).parent if scn.source and Path(scn.source).is_file() else Path.cwd()
        path = Path(tr.file) if Path(tr.file).is_absolute() else base / tr.file
        if tr.heights_m:
            fail("terrain.file", "give the heights inline (heights_m) or in a file, not both")
        try:
            if path.suffix == ".npy":
                grid = np.load(path, allow_pickle=False)
            else:
                grid = np.loadtxt(path, delimiter=",", ndmin=2)
        except OSError as e:
            fail("terrain.file", f"cannot read {path}: {e.strerror or e}")
        except ValueError as e:
            fail("terrain.file", f"{path}: not a grid of numbers ({e})")
        if grid.ndim != 2 or grid.dtype.kind not in "fiu":
            fail("terrain.file", f"{path}: expected a 2-D grid of heights, got shape {grid.shape} ({grid.dtype})")
        if grid.size > MAX_TERRAIN_POSTS:
            fail("terrain.file", f"{path}: {grid.size} posts; at most {MAX_TERRAIN_POSTS}")
        tr.heights_m = grid.astype(float).tolist()
        tr.file = ""  # read once (a campaign's variants are built from this scenario)
    if not tr.heights_m:
        return None
    rows = tr.heights_m
    if len(rows) < 2 or any(len(r) != len(rows[0]) for r in rows) or len(rows[0]) < 2:
        fail("terrain.heights_m", f"a rectangular grid of at least 2 x 2 posts, got rows of "
                                  f"{sorted({len(r) for r in rows})[:4]} posts in {len(rows)} rows")
    if len(rows) * len(rows[0]) > MAX_TERRAIN_POSTS:
        fail("terrain.heights_m", f"{len(rows) * len(rows[0])} posts; at most {MAX_TERRAIN_POSTS}")
    lo, hi = TERRAIN_HEIGHT_M
    for j, r in enumerate(rows):
        for i, h in enumerate(r):
            if not (math.isfinite(h) and lo <= h <= hi):
                fail(f"terrain.heights_m[{j}][{i}]", f"{h} m; heights are finite, in [{lo:g}, {hi:g}] m")
    if not 0.1 <= tr.spacing_m <= 1e4:
        fail("terrain.spacing_m", f"{tr.spacing_m} m must be in [0.1, 10000]")
    if len(tr.origin_enu) != 2:
        fail("terrain.origin_enu", f"expected [x0, y0] in metres ENU, got {tr.origin_enu}")
    x0, y0 = tr.origin_enu
    far = max(abs(x0), abs(y0), abs(x0 + (len(rows[0]) - 1) * tr.spacing_m), abs(y0 + (len(rows) - 1) * tr.spacing_m))
    if far > MAX_COORDINATE_M:
        fail("terrain", f"the grid reaches {far:.0f} m from the origin; the world ends at {MAX_COORDINATE_M:.0f} m")
    from zuav.models.scene import Terrain

    return Terrain(tr)


def _buildings(scn: Scenario, b: Buildings, here: str, fail) -> list[Obstacle]:
    """The GeoJSON file's footprints as prism obstacles in the scenario's ENU frame. shapely parses and
    checks the geometry (a self-intersecting footprint is refused, holes are dropped: the drone cannot fly
    into a courtyard here)."""
    import json

    import numpy as np
    from shapely.geometry import shape
    from shapely.validation import explain_validity

    from zuav.models.frames import GeodeticOrigin

    base = Path(scn.source).parent if scn.source and Path(scn.source).is_file() else Path.cwd()
    path = Path(b.geojson) if Path(b.geojson).is_absolute() else base / b.geojson
    try:
        doc = json.loads(path.read_text())
    except OSError as e:
        fail(f"{here}.geojson", f"cannot read {path}: {e.strerror}")
    except json.JSONDecodeError as e:
        fail(f"{here}.geojson", f"{path} is not JSON: {e}")
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        fail(f"{here}.geojson", f"{path}: expected a GeoJSON FeatureCollection")
    o = scn.origin
    origin = GeodeticOrigin(o.lat_deg, o.lon_deg, o.alt_m)
    out: list[Obstacle] = []
    for j, feat in enumerate(feats):
        where = f"{here}.geojson: {path.name} features[{j}]"
        try:
            geom = shape(feat["geometry"])
        except Exception as e:  # noqa: BLE001 - shapely's errors for malformed geometry vary by kind
            fail(where, f"not a geometry: {e}")
        if geom.geom_type not in ("Polygon", "MultiPolygon"):
            fail(where, f"a {geom.geom_type}; buildings are Polygon or MultiPolygon footprints")
        if not geom.is_valid:
            fail(where, f"invalid footprint: {explain_validity(geom)}")
        props = feat.get("properties") or {}
        height = props.get(b.height_property, b.default_height_m)
        if not isinstance(height, (int, float)) or not 0.0 < float(height) <= 1e4:
            fail(where, f"{b.height_property} = {height!r}: a height in (0, 10000] m")
        name = str(props.get(b.id_property, f"building{len(scn.obstacles) + len(out)}"))
        parts = list(geom.geoms) if geom.geom_type == "MultiPolygon" else [geom]
        for k, part in enumerate(parts):
            lon, lat = np.array(part.exterior.coords).T[:2]
            ring = origin.geodetic_to_enu(lat, lon, np.full(lat.shape, o.alt_m))[:-1, :2]  # GeoJSON rings repeat their first point
            if len(ring) > 64:
                fail(where, f"{len(ring)} vertices; at most 64 per footprint (simplify it)")
            if np.abs(ring).max() > MAX_COORDINATE_M:
                fail(where, f"more than {MAX_COORDINATE_M:.0f} m from the origin")
            ident = re.sub(r"[^A-Za-z0-9_-]", "_", name) + (f"-{k}" if len(parts) > 1 else "")
            out.append(Obstacle(center=[0.0, 0.0], shape="prism", footprint=ring.round(3).tolist(),
                                height_m=float(height), id=ident, mapped=True))
    return out


def _check_obstacle(ob: Obstacle, here: str, fail) -> None:
    dim = 3 if ob.shape == "sphere" else 2
    what = "[x, y, z]" if dim == 3 else "[x, y]"
    if len(ob.center) != dim or not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE_M for x in ob.center):
        fail(f"{here}.center", f"expected {what} in metres ENU inside the world for a {ob.shape}, got {ob.center}")
    if ob.shape == "box":
        if len(ob.size_m) != 2 or not all(0.0 < x <= 1e4 for x in ob.size_m):
            fail(f"{here}.size_m", f"a box needs [length, width] in (0, 10000] m, got {ob.size_m}")
    elif ob.shape == "prism":
        fp = ob.footprint
        if not 3 <= len(fp) <= 64 or any(len(q) != 2 or max(abs(x) for x in q) > MAX_COORDINATE_M for q in fp):
            fail(f"{here}.footprint", f"a prism needs 3 to 64 points [x, y] in metres, got {len(fp)}")
    elif not 0.0 < ob.radius_m <= 1e4:
        fail(f"{here}.radius_m", f"{ob.radius_m}: a {ob.shape} needs a radius in (0, 10000] m")
    if ob.shape != "sphere":
        if not 0.0 < ob.height_m <= 1e4:
            fail(f"{here}.height_m", f"{ob.height_m}: its top must be in (0, 10000] m above the ground")
        if not 0.0 <= ob.base_m < ob.height_m:
            fail(f"{here}.base_m", f"{ob.base_m}: its base must be on or above the ground and below its top (height_m)")
    if not math.isfinite(ob.yaw_deg) or abs(ob.yaw_deg) > 360.0:
        fail(f"{here}.yaw_deg", f"{ob.yaw_deg} must be in [-360, 360]")
    if ob.id and not _NAME.match(ob.id):
        fail(f"{here}.id", f"{ob.id!r} must use only letters, digits, '_' and '-'")
    last_t = -math.inf
    for j, p in enumerate(ob.path):
        if len(p) != dim + 1:
            fail(f"{here}.path[{j}]", f"expected [t_s, {what[1:-1]}], got {len(p)} values")
        if not all(math.isfinite(x) for x in p) or p[0] <= last_t:
            fail(f"{here}.path[{j}]", f"times must increase and values be finite (t = {p[0]} after {last_t})")
        if max(abs(x) for x in p[1:]) > MAX_COORDINATE_M:
            fail(f"{here}.path[{j}]", f"{p[1:]} is outside the world ({MAX_COORDINATE_M:.0f} m)")
        last_t = p[0]


def _vec(a, fld: str, n: int, here: str, fail, bound: float = MAX_COORDINATE_M) -> None:
    v = getattr(a, fld)
    if len(v) != n:
        fail(f"{here}.{fld}", f"expected {n} values, got {len(v)}")
    if max((abs(x) for x in v), default=0.0) > bound:
        fail(f"{here}.{fld}", f"{v} is beyond {bound:g}")


def _check_attacker(a: Attacker, here: str, names: set[str], ids: set[int], duration: float, fail) -> None:
    if not _NAME.match(a.id):
        fail(f"{here}.id", f"{a.id!r} must use only letters, digits, '_' and '-' (it becomes a bus key)")
    if a.id in names:
        fail(f"{here}.id", f"duplicate emitter/attacker id {a.id!r}")
    names.add(a.id)
    _vec(a, "pos", 3, here, fail)
    for fld in ("offset_enu", "target_enu"):
        _vec(a, fld, 3, here, fail, 1e7)
    _vec(a, "pattern_vel_enu", 3, here, fail, 100.0)
    _vec(a, "moment_am2", 3, here, fail, 1e4)  # the bound the air message carries (a large electromagnet)
    last_t = -math.inf
    for j, p in enumerate(a.path):
        if len(p) != 4:
            fail(f"{here}.path[{j}]", f"expected [t_s, x, y, z], got {len(p)} values")
        if p[0] <= last_t:
            fail(f"{here}.path[{j}]", f"times must increase (t = {p[0]} after {last_t})")
        if max(abs(x) for x in p[1:]) > MAX_COORDINATE_M:
            fail(f"{here}.path[{j}]", f"{p[1:]} is outside the world ({MAX_COORDINATE_M:.0f} m)")
        last_t = p[0]
    for t in a.targets:
        if t not in ids:
            fail(f"{here}.targets", f"no vehicle with id {t}")
    # physical bounds: what a field transmitter, loudspeaker or laser can be [D]
    for fld, lo, hi in (("eirp_dbm", -100.0, 90.0), ("speed_m_s", 0.0, 1e3), ("accel_m_s2", 1e-6, 1e3),
                        ("delay_s", 0.0, 10.0), ("spoof_eph_m", 0.0, 1e4), ("spl_1m_db", 0.0, 200.0),
                        ("freq_hz", 0.0, 1e6), ("power_w", 0.0, 1e5), ("divergence_rad", 1e-9, 3.2),
                        ("radius_m", 0.0, 1e4), ("tracker_sigma_m", 0.0, 1e4), ("tracker_latency_s", 0.0, 10.0), ("swing_asymmetry", 0.0, 1.0),
                        ("time_offset_s", -1e5, 1e5), ("time_drift", -1.0, 1.0), ("standoff_m", 0.0, 1e3),
                        ("sweep_mhz", 2.046, 100.0),
                        ("width_deg", 0.0, 360.0), ("reach_m", 0.0, 1e4), ("range_offset_m", -20.0, 20.0)):
        if not lo <= getattr(a, fld) <= hi:
            fail(f"{here}.{fld}", f"{getattr(a, fld)} is impossible here; must be in [{lo:g}, {hi:g}]")
    if a.power_margin_db is not None and not (a.kind == "gnss-spoof" and 0.0 <= a.power_margin_db <= 30.0):
        fail(f"{here}.power_margin_db", f"{a.power_margin_db}: a gnss-spoof's margin over the sky, 0-30 dB "
                                        "(other kinds have no power control)")
    if a.tracker == "perfect":
        default = Attacker(id="x", kind=a.kind)
        for fld in ("tracker_sigma_m", "tracker_latency_s"):
            if getattr(a, fld) not in (0.0, getattr(default, fld)):
                fail(f"{here}.{fld}", f"{getattr(a, fld)}: a perfect tracker has no noise or latency "
                                      "(tracker = \"measured\" uses them)")
        a.tracker_sigma_m, a.tracker_latency_s = 0.0, 0.0
    if a.kind == "rid-spoof" and not -50.0 <= a.eirp_dbm <= 40.0:
        fail(f"{here}.eirp_dbm", f"{a.eirp_dbm} dBm is no Bluetooth or Wi-Fi transmitter (-50..40)")
    if a.kind == "rid-spoof" and not 1 <= a.ghosts <= 255:
        fail(f"{here}.ghosts", f"{a.ghosts}; one emitter sends 1..255 ghosts")
    if a.ghost_offsets_enu and (len(a.ghost_offsets_enu) != a.ghosts or any(
            len(o) != 3 or max(abs(x) for x in o) > 1e4 for o in a.ghost_offsets_enu)):
        fail(f"{here}.ghost_offsets_enu", f"one [e, n, u] offset (within 10 km) per ghost: {a.ghosts} of them")
    if a.kind == "rid-spoof" and a.ghost_motion == "replay" and len(a.targets) != 1:
        fail(f"{here}.targets", "ghosts that replay a real track need exactly one target: the drone to copy")
    if a.kind == "rid-spoof" and a.ghost_ids == "clone" and a.clone_of not in ids:
        fail(f"{here}.clone_of", f"no vehicle with id {a.clone_of} to clone")
    if a.kind == "net-inject" and len(a.targets) != 1:
        fail(f"{here}.targets", "a net injector forges one drone's broadcasts: give exactly one target")
    if a.kind == "net-inject" and not -50.0 <= a.eirp_dbm <= 40.0:
        fail(f"{here}.eirp_dbm", f"{a.eirp_dbm} dBm: a net injector's radio transmits -50..40 dBm")
    if a.kind == "mavlink" and not 1 <= a.spoof_sysid <= 255:
        fail(f"{here}.spoof_sysid", f"{a.spoof_sysid}: a MAVLink system id is 1..255")
    if a.kind == "mavlink" and not 0.0 < a.rate_hz <= 1000.0:
        fail(f"{here}.rate_hz", f"{a.rate_hz}: must be in (0, 1000] frames per second")
    if a.kind == "mavlink" and a.band == "gnss-l1":
        a.band = "900mhz"  # a link attacker's radio is on the link's band
    if a.kind == "gnss-spoof" and a.band != "gnss-l1":
        fail(f"{here}.band", f"a GNSS spoofer transmits on gnss-l1, not {a.band}")
    if a.kind == "gnss-spoof" and a.strategy == "step" and not any(a.offset_enu) and a.spoof_eph_m == 0.0:
        fail(f"{here}.offset_enu", "a step spoofer needs a non-zero offset")
    if a.kind == "gnss-spoof" and a.strategy == "ramp" and not any(a.offset_enu):
        fail(f"{here}.offset_enu", "a ramp (drag-off) needs a direction and limit: a non-zero offset_enu")
    act = a.activation
    for j, w in enumerate(act.windows):
        if len(w) != 2 or not w[1] > w[0]:
            fail(f"{here}.activation.windows[{j}]", f"expected [start_s, stop_s] with stop after start, got {w}")
    for j, sw in enumerate(act.script):
        if len(sw) != 2 or sw[1] not in (0, 1):
            fail(f"{here}.activation.script[{j}]", f"expected [t_s, 1 | 0], got {sw}")
    if act.script and not act.user:
        fail(f"{here}.activation.script", "a user script needs activation.user = true")
    if act.within_m < 0:
        fail(f"{here}.activation.within_m", f"{act.within_m} m must be >= 0")
    if act.duty_period_s < 0 or not 0 <= act.duty_on_s <= act.duty_period_s:
        if act.duty_period_s or act.duty_on_s:
            fail(f"{here}.activation.duty_on_s", "needs 0 <= duty_on_s <= duty_period_s")
    r = act.region
    if r is not None:
        rh = f"{here}.activation.region"
        if bool(r.polygon) == bool(r.center):
            fail(rh, "give either center and radius_m (a circle) or polygon (corners [[x, y], ...])")
        if r.center and (len(r.center) != 2 or not 0 < r.radius_m <= 10 * MAX_COORDINATE_M):
            fail(rh, f"a circle needs center = [x, y] and 0 < radius_m <= {10 * MAX_COORDINATE_M:g}")
        if r.center and max(abs(x) for x in r.center) > MAX_COORDINATE_M:
            fail(f"{rh}.center", f"{r.center} is outside the world ({MAX_COORDINATE_M:.0f} m)")
        if r.polygon and (len(r.polygon) < 3 or any(len(c) != 2 for c in r.polygon)):
            fail(f"{rh}.polygon", "needs at least 3 corners, each [x, y]")
        for j, c in enumerate(r.polygon):
            if max(abs(x) for x in c) > MAX_COORDINATE_M:
                fail(f"{rh}.polygon[{j}]", f"{c} is outside the world ({MAX_COORDINATE_M:.0f} m)")
        if max(abs(r.min_alt_m), abs(r.max_alt_m)) > 1e5:
            fail(rh, "altitudes beyond 100 km")
        if not r.min_alt_m < r.max_alt_m:
            fail(rh, "needs min_alt_m < max_alt_m")


def parse_scenario(text: str, where: str = "<string>") -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{where}: not valid TOML: {e}") from None
    return scenario_from_dict(raw, where)


def scenario_from_dict(raw: dict, where: str = "<dict>") -> Scenario:
    """A scenario from its TOML document as a dict (a campaign's variant), checked as a file is."""
    raw = dict(raw)
    raw.pop("source", None)
    try:
        scn = msgspec.convert(raw, Scenario)
    except msgspec.ValidationError as e:
        msg = str(e)
        m = re.search(r" - at `\$\.?(.*)`$", msg)
        field = m.group(1) if m else "(top level)"
        msg = msg[: m.start()] if m else msg
        raise ScenarioError(f"{where}: {field or '(top level)'}: {msg}") from None
    scn.source = where  # before the checks: a key_file is found beside the scenario
    _check(scn, where)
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
