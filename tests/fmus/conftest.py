"""The family texts of tests/fmus/families.py, importable by the tests of this folder."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def families():
    spec = importlib.util.spec_from_file_location("calib_test_families", Path(__file__).parent / "families.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
