"""Every settings class of calib rejects unknown keys (python-control's kwargs_test is the pattern):
the test walks the package, so a new settings class is covered the day it is added."""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil

import pytest

import calib
from calib.errors import ConfigError
from calib.settings import settings_from_mapping

SKIP = {"calib.toolchain", "calib.plant"}
"""Packages whose import needs optional tools; their settings are FMU/toolchain options."""


def settings_classes() -> list[type]:
    found = {}
    for info in pkgutil.walk_packages(calib.__path__, "calib."):
        if any(info.name.startswith(s) for s in SKIP) or info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if (isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == info.name
                    and name.endswith(("Settings", "Options"))):
                found[f"{info.name}.{name}"] = obj
    return [found[k] for k in sorted(found)]


CLASSES = settings_classes()


def test_the_walk_finds_the_settings_classes():
    names = {c.__name__ for c in CLASSES}
    assert {"GLISSettings", "MetaGLISSettings", "ValidationSettings", "SweepSettings", "AutoencoderSettings",
            "PCASettings", "MPCSettings", "ExperimentSettings", "DemoSettings"} <= names


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_unknown_keys_are_rejected_with_the_closest_valid_one(cls):
    fields = dataclasses.fields(cls)
    key = f"{fields[0].name}x" if fields else "bogus"
    hint = f" \\(did you mean '{fields[0].name}'\\?\\)" if fields else ""
    with pytest.raises(ConfigError, match=f"unknown setting '{key}'{hint}"):
        settings_from_mapping(cls, {key: 1})
    from_dict = getattr(cls, "from_dict", None)
    if from_dict is not None:
        with pytest.raises(ConfigError, match="unknown setting"):
            from_dict({key: 1})


DEFAULTED = [c for c in CLASSES if dataclasses.fields(c) and all(
    f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING for f in dataclasses.fields(c))]


@pytest.mark.parametrize("cls", DEFAULTED, ids=lambda c: c.__name__)
def test_defaults_are_valid_and_frozen(cls):
    settings = cls()  # the library's defaults never raise (the CLI's are the same objects)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(settings, dataclasses.fields(cls)[0].name, None)
