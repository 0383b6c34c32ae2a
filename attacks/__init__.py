"""Attack models (DESIGN.md §6): what attackers emit, as pure strategies over time and observations.

Installed as ``zuav.attacks``. Built on the models' propagation and effect records; never imported by
the models themselves.
"""
