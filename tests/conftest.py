import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def demo_path() -> Path:
    return ROOT / "scenarios" / "demo.toml"


@pytest.fixture
def procs():
    from procs import Procs

    p = Procs()
    yield p
    p.cleanup()
