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
        for attr in ("modelIdentifier", "canHandleVariableCommunicationStepSize", "fixedInternalStepSize",
                     "canInterpolateInputs", "maxOutputDerivativeOrder", "canGetAndSetFMUstate",
                     "canSerializeFMUstate", "canBeInstantiatedOnlyOncePerProcess", "hasEventMode",
                     "providesIntermediateUpdate", "mightReturnEarlyFromDoStep"):
            if hasattr(cs, attr):
                caps[attr] = getattr(cs, attr)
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
        "default_experiment": (
            {"start": de.startTime, "stop": de.stopTime, "step": de.stepSize, "tolerance": de.tolerance}
            if de is not None else {}
        ),
        "provenance": fmu_provenance(path),
        "variables": [vars_row(v) for v in _variables(md).values()],
    }


def vars_row(v) -> dict[str, Any]:
    return {
        "name": v.name,
        "causality": v.causality,
        "variability": v.variability,
        "start": v.start,
        "min": v.min,
        "max": v.max,
        "unit": v.unit,
        "description": v.description,
        "type": v.type,
        "value_reference": v.value_reference,
    }
