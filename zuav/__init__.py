"""zuav: a simulator for cyber-physical security research on UAVs."""

from zuav import _kernel_cache

__version__ = "0.1.0"

_kernel_cache.check()  # before any kernel loads from numba's cache (zuav._kernel_cache says why)
