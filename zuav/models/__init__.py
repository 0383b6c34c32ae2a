"""Pure, vectorised models of a UAV. The first array axis is always the vehicle.

No module here imports zenoh, opens a socket, reads a clock or draws from a global RNG:
time and ``numpy.random.Generator`` streams are passed in (DESIGN.md §1).
"""
