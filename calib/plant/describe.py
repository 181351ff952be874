"""What an FMU offers, as plain data: version, co-simulation capabilities, binaries, variables."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def describe_fmu(path: str | os.PathLike) -> dict[str, Any]:
    """Summary of an FMU for ``calib fmu inspect``; works without a binary for this platform."""
    from calib.plant.session import _variables, fmu_archive_names, fmu_provenance, read_description

    path = Path(path)
    names = fmu_archive_names(path)
    md = read_description(path)

    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
    if any(n.startswith("sources/") for n in names):
        platforms.append("c-code")
    cs = md.coSimulation
    caps = {}
    if cs is not None:
        # FMPy's CoSimulation class carries the attributes of every FMI version: show this one's.
        for attr in _CAPABILITIES + (_CAPABILITIES_3 if md.fmiVersion.startswith("3") else _CAPABILITIES_2):
            value = getattr(cs, attr, None)
            if value is not None:
                caps[attr] = value
    de = md.defaultExperiment
    return {
        "path": str(path),
        "fmi_version": md.fmiVersion,
        "model_name": md.modelName,
        "description": md.description or "",
        "generation_tool": md.generationTool or "",
        "guid": md.guid,
        "co_simulation": cs is not None,
        "model_exchange": md.modelExchange is not None,
        "capabilities": caps,
        "platforms": platforms,
        "default_experiment": _default_experiment(de),
        "provenance": fmu_provenance(path),
        # Array elements (y[1], ...) are names calib accepts; the listing shows each array once.
        "variables": [vars_row(v) for v in _variables(md).values() if not v.array],
    }


_CAPABILITIES = ("modelIdentifier", "canHandleVariableCommunicationStepSize", "canInterpolateInputs",
                 "maxOutputDerivativeOrder", "canGetAndSetFMUstate", "canBeInstantiatedOnlyOncePerProcess")
_CAPABILITIES_2 = ("canRunAsynchronuously", "canSerializeFMUstate", "canNotUseMemoryManagementFunctions")
_CAPABILITIES_3 = ("fixedInternalStepSize", "canSerializeFMUstate", "hasEventMode", "providesIntermediateUpdate",
                   "mightReturnEarlyFromDoStep", "canReturnEarlyAfterIntermediateUpdate",
                   "recommendedIntermediateInputSmoothness")


def _default_experiment(de) -> dict[str, float]:
    """The DefaultExperiment's declared fields as numbers (absent fields left out)."""
    if de is None:
        return {}
    out = {}
    for key, attr in (("start", "startTime"), ("stop", "stopTime"), ("step", "stepSize"), ("tolerance", "tolerance")):
        value = getattr(de, attr, None)
        if value is not None and value != "":
            try:
                out[key] = float(value)
            except (TypeError, ValueError):
                pass
    return out


def vars_row(v) -> dict[str, Any]:
    return {
        "name": v.name,
        "causality": v.causality,
        "variability": v.variability,
        "start": " ".join(f"{s:g}" for s in v.starts) if v.starts else v.start,
        "min": v.min,
        "max": v.max,
        "unit": v.unit,
        "description": v.description,
        "type": v.type_label,
        "dimensions": list(v.shape),
        "value_reference": v.value_reference,
    }
