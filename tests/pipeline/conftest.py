"""Make the user-written test family importable as ``user_plants`` here and in worker processes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

HERE = Path(__file__).parent


@pytest.fixture
def user_plants_on_path(monkeypatch):
    # Spawned workers (process pool, the experiment child) read PYTHONPATH at start.
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
