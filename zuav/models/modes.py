"""The autopilot's vocabulary, in one place and free of heavy imports: flight modes, the commands a
vehicle accepts (the bus's ``Command.kind`` is this list), and what a task does when it ends.

The mapping to MAVLink/PX4 modes comes with the MAVLink endpoint; it maps these names.
"""

from __future__ import annotations

# Flight modes (PX4's nearest: on_ground ~ disarmed, takeoff ~ AUTO.TAKEOFF, hold ~ AUTO.LOITER,
# mission ~ AUTO.MISSION, land ~ AUTO.LAND, rtl ~ AUTO.RTL)
MODE_NAMES = ("on_ground", "takeoff", "hold", "mission", "land", "rtl")
ON_GROUND, TAKEOFF, HOLD, MISSION, LAND, RTL = range(len(MODE_NAMES))

# Commands a vehicle accepts, in the order the autopilot's dispatch table lists them
COMMAND_KINDS = ("takeoff", "goto", "mission", "hold", "land", "rtl", "arm", "disarm", "terminate", "speed",
                 "velocity")
# Commands a vehicle on the ground may take (the others need it airborne). ``arm`` arms it on the ground
# (it takes off on ``takeoff`` or ``mission``, or disarms itself after COM_DISARM_PRFLT); ``disarm`` is
# refused in the air; ``terminate`` stops the motors wherever the vehicle is (PX4's forced disarm and
# flight termination: in the air it falls); ``speed`` sets the cruise speed (MPC_XY_CRUISE). ``velocity`` is a
# velocity setpoint (PX4's offboard velocity control): flown by a vehicle holding in the air, ignored otherwise.
GROUND_COMMANDS = ("takeoff", "mission", "arm", "disarm", "terminate", "speed")

# What a task does when its last target is reached; a mission's end is one of the first three names
END_ACTION_NAMES = ("hold", "land", "mission", "rtl")
THEN_HOLD, THEN_LAND, THEN_MISSION, THEN_RTL = range(len(END_ACTION_NAMES))
MISSION_END_NAMES = ("land", "rtl", "hold")
END_ACTIONS = {name: END_ACTION_NAMES.index(name) for name in MISSION_END_NAMES}
