"""zuav: a simulator for cyber-physical security research on UAVs."""

__version__ = "0.1.0"
