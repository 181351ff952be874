"""Problem families and the resolver that turns a ``--problem`` spec into a family.

A spec is one of:
- a built-in name: ``rosenbrock``, ``cartpole`` (and the others in :data:`BUILTINS`);
- ``package.module:factory``: a callable returning a :class:`~calib.problems.base.Family`;
- a path to a TOML file describing a user FMU family (see ``calib.problems.toml_family``).

Options (``--problem-option key=value``) are passed to the factory as keyword arguments.
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Mapping

from calib.errors import CalibError, ConfigError
from calib.problems.base import CRASH_VALUE, BaseFamily, DeclaredFamily, Evaluation, Family

BUILTINS: dict[str, str] = {
    "rosenbrock": "calib.problems.rosenbrock:RosenbrockFamily",
    "cartpole": "calib.problems.cartpole:CartPoleFamily",
    "curved": "calib.problems.curved:CurvedFamily",
}
"""Built-in family names and where their factories live (imported lazily)."""


def _import_user_module(name: str):
    """``name`` imported; a module in the working directory is found, as ``python -m`` finds it.
    The directory goes on sys.path, which the worker processes started afterwards inherit."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        cwd = os.getcwd()
        if exc.name != name.partition(".")[0] or cwd in sys.path or not (
                Path(cwd, f"{exc.name}.py").is_file() or Path(cwd, exc.name, "__init__.py").is_file()):
            raise
        sys.path.insert(0, cwd)
        return importlib.import_module(name)


def _load_factory(target: str) -> Callable[..., Any]:
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ConfigError(f"problem factory must look like 'package.module:factory', got {target!r}")
    try:
        module = _import_user_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"cannot import module {module_name!r} for problem {target!r}: {exc}") from exc
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ConfigError(f"module {module_name!r} has no attribute {attr!r}") from None


def _call_factory(factory: Callable[..., Any], options: Mapping[str, Any], label: str) -> Family:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        sig = None
    if sig is not None and not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        unknown = sorted(set(options) - set(sig.parameters))
        if unknown:
            raise ConfigError(
                f"unknown option(s) {unknown} for problem {label!r}; it accepts {sorted(sig.parameters)}"
            )
    try:
        family = factory(**options)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, CalibError):
            raise
        # e.g. T_exp=abc reaching float(): the option's value is the user's to fix, in one line.
        raise ConfigError(f"problem {label!r} rejected its options {dict(options)}: {exc}") from exc
    if isinstance(family, BaseFamily):
        return family
    # A user's object: the one place its capabilities are read, into the declared protocol.
    for attr in ("x_space", "theta_space", "evaluate"):
        if not hasattr(family, attr):
            raise ConfigError(f"problem {label!r} returned {type(family).__name__}, which has no {attr!r}")
    # Without a spec of its own, workers rebuild it the way it was built here.
    return DeclaredFamily(family, default_spec={"name": label, "options": dict(options)})


def family_from(problem: Any, options: Mapping[str, Any] | None = None) -> Family:
    """The family a library call names: a spec (a name, a TOML path, a ``{"name", "options"}``
    mapping) with ``options``, or a family object (a BaseFamily, or a user's object seen through
    the declared protocol), whose spec must then resolve in any worker it is sent to."""
    if isinstance(problem, (str, Path, Mapping)):
        return resolve_family(str(problem) if isinstance(problem, Path) else problem, options)
    if options:
        raise ConfigError("problem options go with a problem name or spec, not with a family object")
    return problem if isinstance(problem, BaseFamily) else DeclaredFamily(problem)


def resolve_family(spec: str | Mapping[str, Any], options: Mapping[str, Any] | None = None) -> Family:
    """Build a family from a spec string (or a ``{"name", "options"}`` mapping)."""
    if isinstance(spec, Mapping):
        options = {**dict(spec.get("options", {})), **dict(options or {})}
        spec = str(spec["name"])
    options = dict(options or {})
    if spec in BUILTINS or (":" in spec and not spec.endswith(".toml")):
        from calib.problems.contained import contain, operational_options

        timeout, isolate = operational_options(options, spec)
        target = BUILTINS.get(spec, spec)
        return contain(_call_factory(_load_factory(target), options, spec), spec, timeout, isolate)
    if spec.endswith(".toml"):
        path = Path(spec)
        if not path.is_file():
            raise ConfigError(f"problem file {spec!r} does not exist")
        from calib.problems.contained import operational_options
        from calib.problems.toml_family import family_from_toml

        _, isolate = operational_options(dict(options), spec)  # checked; a TOML family keeps its timeout
        if options.pop("isolate", None) is not None:
            options["isolated"] = isolate
        return family_from_toml(path, **options)
    raise ConfigError(
        f"unknown problem {spec!r}; use one of {sorted(BUILTINS)}, a TOML file, or 'package.module:factory'"
    )


@lru_cache(maxsize=8)
def _cached(spec_key: str) -> Family:
    import json

    return resolve_family(json.loads(spec_key))


def cached_family(spec: Mapping[str, Any]) -> Family:
    """The family for ``spec``, built once per process (workers load an FMU only once)."""
    import json

    return _cached(json.dumps(dict(spec), sort_keys=True))


def parse_options(items: list[str] | None, what: str = "problem option") -> dict[str, Any]:
    """Parse ``key=value`` strings (``what`` names them in the error); values are read as JSON
    where possible (numbers, bools)."""
    import json

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"{what} must look like key=value, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


__all__ = [
    "BUILTINS",
    "CRASH_VALUE",
    "BaseFamily",
    "Evaluation",
    "Family",
    "cached_family",
    "parse_options",
    "resolve_family",
]
