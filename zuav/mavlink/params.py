"""The parameter microservice (reference §A.9): PX4 names, stable indices 0..N-1, a constant count,
byte-wise encoding of INT32s, the PARAM_VALUE echo as the acknowledgement of every PARAM_SET (failed
ones too, with the unchanged value). Parameters with an ``apply`` change the simulated vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from zuav.mavlink.px4 import decode_param, encode_param
from zuav.mavlink.wire import mavlink

REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32


@dataclass
class Param:
    name: str
    ptype: int
    value: float | int
    lo: float
    hi: float
    doc: str
    apply: str = ""  # what it changes in the vehicle (the endpoint's control hook), "" = stored only


# PX4 names and defaults (PX4 parameter reference), with the ranges PX4 declares; the take-off and
# return altitudes, the cruise speed and the acceptance radius change the simulated autopilot
def default_params(sysid: int, takeoff_alt: float, rtl_alt: float, cruise: float, acc_rad: float) -> list[Param]:
    return [
        Param("MIS_TAKEOFF_ALT", REAL32, takeoff_alt, 0.0, 120.0, "take-off altitude above home, m", "takeoff_alt"),
        Param("RTL_RETURN_ALT", REAL32, rtl_alt, 0.0, 120.0, "return altitude above home, m", "rtl_altitude"),
        Param("MPC_XY_CRUISE", REAL32, cruise, 0.5, 12.0, "cruise speed in auto modes, m/s", "cruise_speed"),
        Param("MPC_XY_VEL_MAX", REAL32, 12.0, 0.0, 20.0, "maximum horizontal speed, m/s"),
        Param("NAV_ACC_RAD", REAL32, acc_rad, 0.05, 200.0, "waypoint acceptance radius, m", "acceptance_radius"),
        Param("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "disarm after landing, s"),
        Param("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 20.0, "disarm when armed without take-off, s"),
        Param("COM_RC_IN_MODE", INT32, 1, 0, 4, "RC input mode (1: no RC)"),
        Param("COM_DL_LOSS_T", INT32, 10, 5, 300, "data link loss time-out, s", "dl_loss_t"),
        Param("NAV_DLL_ACT", INT32, 0, 0, 6, "data link loss action (0 off, 1 hold, 2 return, 3 land)", "dll_act"),
        Param("SYS_AUTOSTART", INT32, 4001, 0, 9999999, "airframe (4001: generic quadrotor x)"),
        Param("SYS_HITL", INT32, 0, -1, 2, "hardware in the loop"),
        Param("MAV_SYS_ID", INT32, sysid, 1, 250, "MAVLink system id"),
        Param("MAV_TYPE", INT32, 2, 0, 22, "MAVLink vehicle type (2: quadrotor)"),
        Param("LND_FLIGHT_T_HI", INT32, 0, 0, 2 ** 31 - 1, "flight time, high word"),
        Param("LND_FLIGHT_T_LO", INT32, 0, 0, 2 ** 31 - 1, "flight time, low word"),
    ]


class ParamServer:
    def __init__(self, params: list[Param], on_change: Callable[[Param], str | None] | None = None) -> None:
        self.params = params
        self.index = {p.name: i for i, p in enumerate(params)}
        self.on_change = on_change

    def get(self, name: str):
        return self.params[self.index[name]].value

    def value_msg(self, i: int):
        p = self.params[i]
        return mavlink.MAVLink_param_value_message(p.name.encode("ascii"), encode_param(p.value, p.ptype), p.ptype,
                                                   len(self.params), i)

    def request_list(self) -> list:
        return [self.value_msg(i) for i in range(len(self.params))]

    def lookup(self, param_id, param_index: int) -> int | None:
        if param_index is not None and param_index >= 0:
            return param_index if param_index < len(self.params) else None
        return self.index.get(_name(param_id))

    def request_read(self, msg) -> list:
        i = self.lookup(msg.param_id, msg.param_index)
        if i is None:
            return [mavlink.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                        _name(msg.param_id).encode("ascii", "replace")[:16],
                                                        msg.param_index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)]
        return [self.value_msg(i)]

    def set(self, msg) -> tuple[list, str | None]:
        """PARAM_SET: (replies, a problem worth a STATUSTEXT or None)."""
        name = _name(msg.param_id)
        i = self.index.get(name)
        if i is None:
            return ([mavlink.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                         name.encode("ascii", "replace")[:16], -1,
                                                         mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)],
                    f"param {name!r} does not exist")
        p = self.params[i]
        problem = None
        if msg.param_type not in (REAL32, INT32):
            problem = f"param {name}: type {msg.param_type} unsupported"
        else:
            value = decode_param(msg.param_value, msg.param_type)
            if p.ptype == INT32 and msg.param_type == REAL32:
                value = float(value)
                if not value.is_integer():
                    problem = f"param {name}: {value} is not an integer"
            if problem is None and (not math.isfinite(float(value)) or not p.lo <= float(value) <= p.hi):
                problem = f"param {name}: {value} out of range {p.lo:g}..{p.hi:g}"
            if problem is None:
                old = p.value
                p.value = int(value) if p.ptype == INT32 else float(value)
                if self.on_change is not None:
                    problem = self.on_change(p)
                    if problem is not None:
                        p.value = old
        return [self.value_msg(i)], problem


def _name(param_id) -> str:
    if isinstance(param_id, (bytes, bytearray)):
        param_id = param_id.decode("ascii", "replace")
    return str(param_id).split("\x00", 1)[0]
