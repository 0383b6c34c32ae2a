"""MAVLink 2 for zuav vehicles: a PX4-style vehicle endpoint, cut like MAVSDK's plugins, one module per
microservice (``heartbeat`` and modes, ``commands``, ``mission``, ``params``, ``telemetry``, ``signing``),
each testable on pymavlink frames without a network; ``endpoint`` composes them; ``link`` is the radio
link between a vehicle and the ground; ``hil`` the bridges to external autopilots.

Facts (ids, bit values, what clients expect) are from the project's reference notes on MAVLink, which
cite MAVSDK, QGroundControl, pymavlink, MAVProxy and PX4's sources. NED/FRD conversions happen only in
this package (DESIGN.md §4).
"""
