"""Package discovery (the rest of the metadata is in pyproject.toml).

agents/ and attacks/ sit at the top of the repository as DESIGN.md lays them out, but install inside
the zuav namespace (``zuav.agents``, ``zuav.attacks``) so that no generic top-level package name lands
in site-packages. Every package is found, none is listed by hand: a new subpackage (``zuav.mavlink``
was once forgotten) installs without a change here; tests/test_packaging.py builds the wheel and
checks it holds every package of the tree.
"""

from setuptools import find_packages, setup

MAPPED = {"zuav.agents": "agents", "zuav.attacks": "attacks"}

packages = find_packages(include=["zuav", "zuav.*"])
package_dir = {}
for name, folder in MAPPED.items():
    package_dir[name] = folder
    packages += [name] + [f"{name}.{sub}" for sub in find_packages(folder)]

setup(packages=sorted(packages), package_dir=package_dir)
