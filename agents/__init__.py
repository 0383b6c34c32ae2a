"""Agent processes, one module per kind (installed as ``zuav.agents``)."""
