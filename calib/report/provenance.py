"""What the provenance part of a report lists: command lines, checksums, what a run still lacks."""

from __future__ import annotations

import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from calib.manifest import Manifest, sha256_file
from calib.report.runs import Run


def command_line(manifest: Mapping[str, Any]) -> str:
    cmd = manifest.get("command")
    if isinstance(cmd, list):
        return shlex.join(str(c) for c in cmd)
    return str(cmd or "")


def fmu_checksums(manifest: Manifest) -> list[tuple[str, str]]:
    """sha256 of FMU files a manifest names (inputs, problem options), computed now, when they exist."""
    options = (manifest.spec or manifest.problem).get("options")
    candidates = [(f"inputs.{k}", v) for k, v in manifest.inputs.items()]
    if isinstance(options, Mapping):
        candidates += [(f"problem options.{k}", v) for k, v in options.items()]
    return [(f"{where} = {value} (file as it is now)", sha256_file(value)) for where, value in candidates
            if isinstance(value, str) and value.endswith(".fmu") and Path(value).is_file()]


def checksums(obj: Any, path: str = "") -> list[tuple[str, str]]:
    """Every (where, value) under keys naming a checksum, anywhere in a manifest."""
    out: list[tuple[str, str]] = []
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            where = f"{path}.{k}" if path else str(k)
            if isinstance(v, str) and any(w in str(k).lower() for w in ("sha256", "checksum", "md5")):
                out.append((where, v))
            else:
                out += checksums(v, where)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += checksums(v, f"{path}[{i}]")
    return out


MISSING_HINTS = {
    "dataset": "no meta-dataset: `calib dataset --problem NAME -n PLANTS -o DATASET_DIR` builds one (the hyperparameter and latent-space figures need it)",
    "model": "no trained model: `calib train DATASET_DIR -o MODEL_DIR` (the latent-space figures need it)",
    "validation": "no validation: `calib validate MODEL_DIR` (the guarantee, performance gaps and results table need it)",
}


def missing_stages(runs: Sequence[Run]) -> list[str]:
    kinds = {r.kind for r in runs}
    if kinds & {"demo", "benchmark"} or len(kinds & set(MISSING_HINTS)) > 0:
        return [hint for kind, hint in MISSING_HINTS.items() if kind not in kinds]
    return []
