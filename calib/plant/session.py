"""One session class that drives any FMI 2.0 or 3.0 co-simulation FMU through FMPy's low-level API.

The FMU is extracted and instantiated once per process (extraction is shared between sessions
of the same file); each closed-loop run calls :meth:`FMUPlant.setup` (reset, start values,
initialisation), then steps by the controller's sample time. Names are checked against the
model description with their causality and variability before anything reaches the FMU, so a
user mistake is one clear line; an FMU that fails mid-run raises :class:`SimulationError` with
the time and FMI status, which the closed loop records as a failed experiment.

The closed loop's inner step uses the value-reference fast path (:meth:`input_refs`,
:meth:`output_refs`, :meth:`set_real`, :meth:`get_real`, :meth:`exchange`), which calls the FMU's
C functions directly with preallocated arrays.
"""

from __future__ import annotations

import ctypes
import difflib
import itertools
import os
import shutil
import tempfile
import zipfile
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from calib.errors import FMUError, SimulationError
from calib.manifest import sha256_file

_REAL_TYPES = ("Real", "Float64")
_STATUS2 = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
_STATUS3 = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
_WARNING = 1
_FATAL = 4


@dataclass(frozen=True)
class VariableInfo:
    """One variable of a model description, with the fields calib checks names against.

    An FMI 3 array ``y`` with dimensions (3,) appears as ``y`` (``shape`` (3,)) and as its
    elements ``y[1]``, ``y[2]``, ``y[3]`` (1-based, row-major, as Modelica writes them), each with
    the array's value reference and its flat position in ``element``.
    """

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    initial: str
    start: float | None
    unit: str
    description: str
    min: float | None
    max: float | None
    shape: tuple[int, ...] = ()
    """Dimensions of an FMI 3 array (the whole array's entry); () for scalars and elements."""
    element: int = -1
    """Flat (row-major) index of an array element within its array; -1 otherwise."""
    array: str = ""
    """Name of the array an element belongs to."""
    derivative_of: str = ""
    """The state this variable is the time derivative of ('' if none)."""
    starts: tuple[float, ...] = ()
    """Start values of an array's elements, when the model description gives them."""

    @property
    def is_real(self) -> bool:
        return self.type in _REAL_TYPES

    @property
    def is_array(self) -> bool:
        return bool(self.shape)

    @property
    def type_label(self) -> str:
        """'Float64', or 'Float64[2,3]' for an array."""
        return f"{self.type}[{','.join(map(str, self.shape))}]" if self.shape else self.type

    @property
    def start_settable(self) -> bool:
        """Its start value may be set before initialisation (FMI: initial exact or approx)."""
        if self.causality in ("parameter", "input"):
            return True
        return self.initial in ("exact", "approx") and self.variability != "constant"


def _float_or_none(text) -> float | None:
    if text is None:
        return None
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _starts(text, size: int) -> tuple[float, ...]:
    """The start values of an array (a space-separated list in FMI 3; one value means all)."""
    if text is None:
        return (0.0,) * size
    try:
        values = [float(s) for s in str(text).split()]
    except ValueError:
        return (0.0,) * size
    if len(values) == 1:
        values = values * size
    return tuple(values) if len(values) == size else (0.0,) * size


def _element_names(name: str, shape: tuple[int, ...]) -> list[str]:
    return [f"{name}[{','.join(str(i + 1) for i in idx)}]" for idx in itertools.product(*(range(n) for n in shape))]


def _variables(model_description) -> dict[str, VariableInfo]:
    out: dict[str, VariableInfo] = {}
    for v in model_description.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None and getattr(v.declaredType, "unit", None) else "")
        shape = tuple(int(n) for n in (getattr(v, "shape", None) or ()))
        derivative = getattr(v, "derivative", None)
        info = VariableInfo(
            name=v.name,
            value_reference=int(v.valueReference),
            type=str(v.type),
            causality=str(v.causality or "local"),
            variability=str(v.variability or "continuous"),
            initial=str(v.initial or ""),
            start=None if shape else _float_or_none(v.start),
            unit=unit or "",
            description=v.description or "",
            min=_float_or_none(v.min),
            max=_float_or_none(v.max),
            shape=shape,
            derivative_of=getattr(derivative, "name", "") or "",
        )
        if shape:
            size = int(np.prod(shape))
            starts = _starts(v.start, size) if v.start is not None else ()
            info = replace(info, starts=starts)
            out[v.name] = info
            for k, element in enumerate(_element_names(v.name, shape)):
                out.setdefault(element, replace(info, name=element, shape=(), element=k, array=v.name,
                                                start=starts[k] if starts else None, starts=()))
        else:
            out[v.name] = info
    return out


def close_matches(name: str, names: Iterable[str]) -> str:
    """'close matches: a, b' for an error message, or '' when nothing is close."""
    names = list(names)
    matches = difflib.get_close_matches(name, names, n=4, cutoff=0.5)
    if not matches:
        lowered = {n.lower(): n for n in names}
        matches = [lowered[m] for m in difflib.get_close_matches(name.lower(), list(lowered), n=4, cutoff=0.5)]
    if not matches:
        # Short names (M, L) are never "close" to a longer guess by ratio; a shared prefix is.
        low = name.lower()
        matches = [n for n in names if n and (low.startswith(n.lower()) or n.lower().startswith(low))][:4]
    return f" (close matches: {', '.join(matches)})" if matches else ""


def fmu_archive_names(path: Path) -> set[str]:
    """The file names inside an FMU, after checking it is a zip holding a model description."""
    if not path.is_file():
        raise FMUError(f"{path}: FMU file not found")
    if not zipfile.is_zipfile(path):
        raise FMUError(f"{path}: not an FMU (not a zip archive)")
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
    if "modelDescription.xml" not in names:
        raise FMUError(f"{path}: not an FMU (the zip has no modelDescription.xml)")
    return names


def read_description(path: Path):
    """FMPy's ModelDescription of an FMU, a malformed one as a one-line FMUError."""
    from fmpy import read_model_description

    try:
        return read_model_description(str(path), validate=False)
    except Exception as exc:  # FMPy raises several kinds on a malformed description
        raise FMUError(f"{path}: invalid modelDescription.xml: {str(exc).splitlines()[0] if str(exc) else exc!r}") from exc


def open_model_description(path: str | os.PathLike):
    """Read and vet an FMU's model description: a zip, an FMU, FMI 2/3 co-simulation, a binary here.

    Returns the FMPy ``ModelDescription``. Each failure is an FMUError naming the file and the
    problem; when only sources are shipped, the message says that ``fmpy compile`` builds a binary.
    """
    import fmpy

    path = Path(path)
    names = fmu_archive_names(path)
    md = read_description(path)
    if md.fmiVersion not in ("2.0", "3.0"):
        raise FMUError(f"{path}: FMI {md.fmiVersion} is not supported; calib drives FMI 2.0 and 3.0 FMUs")
    if md.coSimulation is None:
        kinds = [k for k, v in (("model exchange", md.modelExchange), ("scheduled execution", md.scheduledExecution)) if v]
        raise FMUError(
            f"{path}: no co-simulation interface (it offers {', '.join(kinds) or 'no interface'}); "
            "calib needs a co-simulation FMU"
        )
    platform = fmpy.platform if md.fmiVersion == "2.0" else fmpy.platform_tuple
    identifier = md.coSimulation.modelIdentifier
    binary = f"binaries/{platform}/{identifier}{fmpy.sharedLibraryExtension}"
    if binary not in names:
        platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
        has_sources = any(n.startswith("sources/") and n.endswith(".c") for n in names)
        hint = (
            f"; it ships C sources: `fmpy compile {path}` builds one" if has_sources else "; it ships no C sources either"
        )
        raise FMUError(
            f"{path}: no binary for this platform ({platform}); binaries for: {', '.join(platforms) or 'none'}{hint}"
        )
    return md


def fmu_provenance(path: str | os.PathLike) -> dict[str, str]:
    """The build record calib stores in its FMUs (source, checksums, versions); {} for others."""
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    for tool in root.iter("Tool"):
        if tool.get("name") == "calib":
            for build in tool.iter("Build"):
                return dict(build.attrib)
    for annotation in root.iter("Annotation"):
        if annotation.get("type") == "calib":
            for build in annotation.iter("Build"):
                return dict(build.attrib)
    return {}


# Extraction is shared per process (and by forked children): (resolved path, mtime, size) -> folder.
_EXTRACTED: dict[tuple[str, int, int], str] = {}


def _check_entries(path: Path) -> None:
    """Refuse archive entries that could land outside the extraction folder or mean another path
    on another system (absolute, a drive letter, backslashes), before anything is extracted."""
    with zipfile.ZipFile(path) as zf:
        for name in zf.namelist():
            if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
                raise FMUError(f"{path}: the archive entry {name!r} has an absolute path; an FMU holds relative paths only")
            if "\\" in name:
                raise FMUError(f"{path}: the archive entry {name!r} contains a backslash; FMU paths use forward slashes")


def _remove_extracted(folder: str, pid: int) -> None:
    if os.getpid() == pid:  # a forked child must not delete its parent's folder
        shutil.rmtree(folder, ignore_errors=True)


def _extract(path: Path) -> str:
    from multiprocessing.util import Finalize

    from fmpy import extract

    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    folder = _EXTRACTED.get(key, "")
    if not folder or not os.path.isdir(folder):
        _check_entries(path)
        target = tempfile.mkdtemp(prefix="calib-fmu-")
        try:
            folder = extract(str(path), unzipdir=target)
        except Exception as exc:  # FMPy raises a bare Exception for entries it will not extract
            shutil.rmtree(target, ignore_errors=True)  # no empty extraction folder left behind
            raise FMUError(f"{path}: cannot extract the FMU: {str(exc).splitlines()[0] if str(exc) else exc!r}") from exc
        _EXTRACTED[key] = folder
        # Not atexit: a pool's worker processes leave through os._exit, which skips it (every
        # sweep left one folder per worker behind). multiprocessing runs its finalizers at the
        # exit of its own workers and, from its own atexit hook, of the main process.
        Finalize(None, _remove_extracted, args=(folder, os.getpid()), exitpriority=0)
    return folder


def _dispatch2(env, instance_name, status, category, message) -> None:
    text = message.decode("utf-8", "replace") if message else ""
    sink = _SINKS.get(env or 0)
    if sink is not None:
        sink.append(text)
    else:  # an FMU driven by FMPy directly: print as FMPy's default logger does
        label = _STATUS2[status][4:].upper() if 0 <= status < len(_STATUS2) else str(status)
        print(f"[{label}] {text}")


def _make_dispatch2():
    from fmpy.fmi2 import fmi2CallbackLoggerTYPE

    return fmi2CallbackLoggerTYPE(_dispatch2)


# componentEnvironment token -> the session's message deque (FMI 2 log routing).
_SINKS: dict[int, deque] = {}
_TOKENS = itertools.count(1)
# Module-level so it outlives every session: FMPy's proxy may call it at any time.
_DISPATCH2 = _make_dispatch2()


class ValueRefs:
    """Preallocated value references and a value buffer for the fast path of one name list.

    Names of FMI 3 array elements (``y[2]``) share their array's value reference: the FMU is
    asked for whole arrays (``n_values`` doubles in all) and ``positions`` picks the elements.
    """

    __slots__ = ("names", "vrs", "n", "n_values", "values", "positions", "segments", "_n", "_nv", "_vr_ptr",
                 "_val_ptr", "_buf")

    def __init__(self, names: Sequence[str], vrs: Sequence[int], sizes: Sequence[int] | None = None,
                 positions: Sequence[int] | None = None):
        self.names = tuple(names)
        self.n = len(self.names)
        self._n = ctypes.c_size_t(len(vrs))  # passed as is: ctypes would convert an int every call
        self.vrs = (ctypes.c_uint32 * max(len(vrs), 1))(*vrs)
        self.values = np.zeros(self.n)
        if sizes is None:
            self.n_values, self.positions, self.segments = self.n, None, ()
            self._buf = self.values
        else:
            offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
            self.n_values = int(offsets[-1])
            self.positions = np.asarray(positions, dtype=np.intp)
            self.segments = tuple((int(vr), int(o), int(s)) for vr, o, s in zip(vrs, offsets, sizes))
            self._buf = np.zeros(self.n_values)
        self._nv = ctypes.c_size_t(self.n_values)
        self._vr_ptr = ctypes.cast(self.vrs, ctypes.c_void_p)
        self._val_ptr = self._buf.ctypes.data_as(ctypes.c_void_p)

    def __repr__(self) -> str:
        return f"ValueRefs({list(self.names)})"


class FMUPlant:
    """A co-simulation FMU (FMI 2.0 or 3.0), extracted and instantiated once, reset per run.

    Parameters
    ----------
    path:
        The .fmu file.
    instance_name:
        Instance name passed to the FMU (appears in its log messages).
    step_size:
        Default communication step for :meth:`do_step` in seconds; None takes the FMU's
        DefaultExperiment stepSize (or 1 ms when it has none).

    Typical closed loop::

        with FMUPlant("fmus/CartPole.fmu") as plant:
            u, y = plant.input_refs(["F"]), plant.output_refs(["p", "psi"])
            plant.setup({"M": 1.2, "psi0": 0.17})
            for k in range(n):
                y_k = plant.exchange(u, [force], 0.02, y)
    """

    def __init__(self, path: str | os.PathLike, *, instance_name: str = "calib", step_size: float | None = None):
        self.path = Path(path)
        self.model_description = open_model_description(self.path)
        md = self.model_description
        self.fmi_version = int(md.fmiVersion[0])
        self.name = md.modelName or self.path.stem
        self.variables: dict[str, VariableInfo] = _variables(md)
        default = md.defaultExperiment.stepSize if md.defaultExperiment is not None else None
        self.step_size = float(step_size if step_size is not None else (default or 1e-3))
        if not self.step_size > 0:
            raise FMUError(f"step_size must be positive seconds, got {self.step_size!r}")
        self.instance_name = instance_name
        self.checksum = sha256_file(self.path)
        """sha256 of the .fmu file, for run manifests."""
        self.provenance = fmu_provenance(self.path)
        """calib's build record (source_sha256, toolchain_sha256, versions); {} for other FMUs."""
        self.time = 0.0
        self._state = "closed"
        self._messages: deque[str] = deque(maxlen=20)
        self._log_token = next(_TOKENS)
        self._set_cache: dict = {}
        self._array_starts = {v.value_reference: np.array(v.starts or [0.0] * int(np.prod(v.shape)), dtype=float)
                              for v in self.variables.values() if v.is_array}
        self._array_values = {vr: s.copy() for vr, s in self._array_starts.items()}
        self._fmu = None
        self._unzipdir = _extract(self.path)
        self._instantiate()

    # -- lifetime ---------------------------------------------------------------------------------

    def _arm_logger(self) -> None:
        """(Re)install the FMI 2 log dispatcher behind FMPy's formatting proxy.

        FMPy's proxy keeps ONE global Python logger (the last one registered, by FMPy or by us);
        pointing it at our module-level dispatcher, which never dies, keeps it valid even if
        code in between registered a logger that has since been freed.
        """
        from fmpy.logging import addLoggerProxy

        self._callbacks.logger = _DISPATCH2
        addLoggerProxy(ctypes.byref(self._callbacks))

    def _log3(self, env, status, category, message):
        self._messages.append(message.decode("utf-8", "replace") if message else "")

    def _instantiate(self) -> None:
        from fmpy.fmi1 import FMICallException

        md = self.model_description
        common = dict(
            guid=md.guid,
            unzipDirectory=self._unzipdir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=self.instance_name,
        )
        cwd = os.getcwd()  # FMPy changes into the binary's folder and stays there when loading fails
        try:
            try:
                if self.fmi_version == 2:
                    from fmpy.fmi2 import FMU2Slave

                    fmu = FMU2Slave(**common)
                else:
                    from fmpy.fmi3 import FMU3Slave

                    fmu = FMU3Slave(**common)
            except Exception as exc:  # FMPy wraps the loader's OSError in a bare Exception
                raise FMUError(f"{self.path}: cannot load the FMU's binary: {self._load_cause(exc)}") from exc
            try:
                if self.fmi_version == 2:
                    from fmpy.fmi2 import fmi2CallbackFunctions
                    from fmpy.fmi2 import defaultCallbacks

                    cb = fmi2CallbackFunctions()
                    cb.allocateMemory = defaultCallbacks.allocateMemory
                    cb.freeMemory = defaultCallbacks.freeMemory
                    cb.componentEnvironment = self._log_token
                    _SINKS[self._log_token] = self._messages
                    self._callbacks = cb
                    # FMI 2 loggers are variadic: FMPy's native proxy formats the message for Python.
                    self._arm_logger()
                    fmu.instantiate(callbacks=cb)
                else:
                    fmu.instantiate(logMessage=self._log3)
            except FMICallException as exc:
                raise FMUError(f"{self.path}: {exc}{self._last_message()}") from exc
            except Exception as exc:  # FMPy raises a bare Exception when instantiate returns NULL
                cause = self._last_message() or (f": {exc}" if str(exc) else "")
                raise FMUError(f"{self.path}: the FMU refused to instantiate{cause}") from exc
        finally:
            os.chdir(cwd)
        self._fmu = fmu
        self._state = "instantiated"
        self._bind_fast_path()

    def _load_cause(self, exc: BaseException) -> str:
        """The loader's own words ('file too short', 'undefined symbol: ...'), without temp paths."""
        inner = exc.__context__ if isinstance(exc.__context__, OSError) else exc
        text = str(inner) or type(inner).__name__
        folder = str(self._unzipdir)
        return text.replace(folder + os.sep, "").replace(folder, "")

    def _bind_fast_path(self) -> None:
        # Fresh function pointers (dll[name] is not cached) so FMPy's own argtypes stay untouched.
        dll = self._fmu.dll
        vp, sz, dbl = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_double
        self._component = ctypes.c_void_p(self._fmu.component)
        if self.fmi_version == 2:
            self._c_set = dll["fmi2SetReal"]
            self._c_set.argtypes = [vp, vp, sz, vp]
            self._c_get = dll["fmi2GetReal"]
            self._c_get.argtypes = [vp, vp, sz, vp]
            self._c_step = dll["fmi2DoStep"]
            self._c_step.argtypes = [vp, dbl, dbl, ctypes.c_int]
        else:
            self._c_set = dll["fmi3SetFloat64"]
            self._c_set.argtypes = [vp, vp, sz, vp, sz]
            self._c_get = dll["fmi3GetFloat64"]
            self._c_get.argtypes = [vp, vp, sz, vp, sz]
            self._c_step = dll["fmi3DoStep"]
            self._c_step.argtypes = [vp, dbl, dbl, ctypes.c_bool, vp, vp, vp, vp]
            self._flags = (ctypes.c_bool * 3)()
            self._last_time = ctypes.c_double()
            base = ctypes.addressof(self._flags)
            self._flag_ptrs = tuple(ctypes.c_void_p(base + i * ctypes.sizeof(ctypes.c_bool)) for i in range(3))
            self._last_ptr = ctypes.cast(ctypes.byref(self._last_time), ctypes.c_void_p)
        p = "fmi2" if self.fmi_version == 2 else "fmi3"
        self._c_reset = dll[p + "Reset"]
        self._c_reset.argtypes = [vp]
        self._c_enter = dll[p + "EnterInitializationMode"]
        self._c_exit = dll[p + "ExitInitializationMode"]
        self._c_exit.argtypes = [vp]
        if self.fmi_version == 2:
            self._c_setup = dll["fmi2SetupExperiment"]
            self._c_setup.argtypes = [vp, ctypes.c_int, dbl, dbl, ctypes.c_int, dbl]
            self._c_setup.restype = ctypes.c_int
            self._c_enter.argtypes = [vp]
        else:
            self._c_enter.argtypes = [vp, ctypes.c_bool, dbl, dbl, ctypes.c_bool, dbl]
        for f in (self._c_set, self._c_get, self._c_step, self._c_reset, self._c_enter, self._c_exit):
            f.restype = ctypes.c_int

    def close(self) -> None:
        """Terminate and free the instance; safe to call twice."""
        fmu, self._fmu = self._fmu, None
        if fmu is None:
            return
        if self.fmi_version == 2:
            self._arm_logger()  # terminate may log
        try:
            if self._state == "initialized":
                try:
                    fmu.terminate()
                except Exception:  # terminate failing must not keep the instance alive
                    pass
            fmu.freeInstance()
        finally:
            self._state = "closed"
            _SINKS.pop(self._log_token, None)

    def __enter__(self) -> "FMUPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # a forgotten close() must not leak the instance
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"FMUPlant({str(self.path)!r}, FMI {self.fmi_version}.0, {self._state})"

    # -- names --------------------------------------------------------------------------------------

    def variable(self, name: str) -> VariableInfo:
        """The variable called ``name``; FMUError with close matches when there is none."""
        try:
            return self.variables[name]
        except KeyError:
            raise FMUError(f"{self.path.name}: no variable named {name!r}{close_matches(name, self.variables)}") from None

    def names(self, causality: str | None = None) -> list[str]:
        """Variable names, optionally only those of one causality ('input', 'output', 'parameter', ...)."""
        return [n for n, v in self.variables.items() if causality is None or v.causality == causality]

    @property
    def inputs(self) -> list[str]:
        return self.names("input")

    @property
    def outputs(self) -> list[str]:
        return self.names("output")

    def _real(self, name: str) -> VariableInfo:
        v = self.variable(name)
        return check_exchangeable(self.path.name, name, v)

    # -- setup ---------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the instantiated state with the FMU's start values (fmiReset)."""
        self._require_open()
        if self.fmi_version == 2:
            self._arm_logger()
        if self._state == "fatal":
            # After fmiFatal the instance may not be reused: make a new one.
            try:
                self._fmu.freeInstance()
            except Exception:
                pass
            self._fmu = None
            self._instantiate()
        else:
            self._check(self._c_reset(self._component), "reset")
        self._state = "instantiated"
        self.time = 0.0
        self._array_values = {vr: s.copy() for vr, s in self._array_starts.items()}

    def set_parameters(self, values: Mapping[str, float]) -> None:
        """Set parameters by name: fixed ones before initialisation, tunable ones any time."""
        self._require_open()
        self._set_checked("parameter", values)

    def set_start_values(self, values: Mapping[str, float]) -> None:
        """Set start values (parameters, inputs, states with an exact/approx start) before initialisation."""
        self._require_open()
        self._set_checked("start", values)

    def initialize(self, start_time: float = 0.0) -> None:
        """Enter and exit initialisation mode; the FMU is then ready for :meth:`do_step`."""
        self._require_open()
        if self._state != "instantiated":
            raise FMUError(f"{self.path.name}: initialize() needs a fresh instance; call reset() or setup()")
        t0 = float(start_time)
        c = self._component
        if self.fmi_version == 2:
            self._check(self._c_setup(c, 0, 0.0, t0, 0, 0.0), "setupExperiment")
            self._check(self._c_enter(c), "enterInitializationMode")
        else:
            self._check(self._c_enter(c, False, 0.0, t0, False, 0.0), "enterInitializationMode")
        self._check(self._c_exit(c), "exitInitializationMode")
        self._state = "initialized"
        self.time = t0

    def setup(self, start_values: Mapping[str, float] | None = None, start_time: float = 0.0) -> None:
        """reset(), set start values and parameters by name, initialise: the start of every run."""
        self.reset()
        if start_values:
            self.set_start_values(start_values)
        self.initialize(start_time)

    def _check_name(self, role: str, name: str) -> bool:
        """Raise for a name that can never be set in ``role``; True if it may be set after initialisation."""
        v = self._real(name)
        if role == "parameter":
            if v.causality != "parameter":
                raise FMUError(f"{self.path.name}: {name!r} is {_article(v.causality)}, not a parameter")
            return v.variability == "tunable"
        if role == "input":
            if v.causality != "input":
                raise FMUError(
                    f"{self.path.name}: {name!r} is {_article(v.causality)}, not an input; it cannot be set as one"
                )
            return True
        if not v.start_settable:
            raise FMUError(
                f"{self.path.name}: {name!r} is {_article(v.causality)} calculated by the FMU; its start value cannot be set"
            )
        return v.causality == "input" or v.variability == "tunable"

    def _set_checked(self, role: str, values: Mapping[str, float]) -> None:
        # Runs call setup() with the same names every time: check them and build the references once.
        names = tuple(values)
        if not names:
            return
        entry = self._set_cache.get((role, names))
        if entry is None:
            late = [self._check_name(role, n) for n in names]
            refs = self._refs(names)
            entry = self._set_cache[(role, names)] = (refs, late)
        refs, late = entry
        if self._state != "instantiated" and not all(late):
            name = names[late.index(False)]
            v = self.variables[name]
            what = f"parameter {name!r} is {v.variability}" if role == "parameter" else f"start value of {name!r}"
            raise FMUError(
                f"{self.path.name}: {what}: set it before initialisation (reset() or setup() first)"
                if role == "parameter" else
                f"{self.path.name}: {what} can only be set before initialisation (reset() or setup() first)"
            )
        try:
            vals = [float(values[n]) for n in names]
        except (TypeError, ValueError):
            bad = next(n for n in names if not _is_number(values[n]))
            raise FMUError(f"{self.path.name}: value of {bad!r} must be a number, got {values[bad]!r}") from None
        self.set_real(refs, vals)

    # -- stepping by name --------------------------------------------------------------------------

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set inputs by name (FMUError for anything that is not an input)."""
        self._require_open()
        self._set_checked("input", values)

    def set_input(self, name: str, value: float) -> None:
        self.set_inputs({name: value})

    def get(self, names: Sequence[str]) -> np.ndarray:
        """Current values of ``names`` as a float array."""
        self._require_open()
        key = ("get", tuple(names))
        refs = self._set_cache.get(key)
        if refs is None:
            refs = self._set_cache[key] = self._refs(names)
        return self.get_real(refs)

    def get_outputs(self, names: Sequence[str] | None = None) -> dict[str, float]:
        """{name: value} of ``names`` (all outputs by default)."""
        names = list(self.outputs if names is None else names)
        return dict(zip(names, self.get(names).tolist()))

    def do_step(self, dt: float | None = None) -> float:
        """Advance by ``dt`` seconds (default: step_size); returns the new time."""
        dt = self.step_size if dt is None else float(dt)
        if self._state != "initialized":
            self._require_initialized()
        self._step(dt)
        return self.time

    # -- fast path -----------------------------------------------------------------------------------

    def input_refs(self, names: Sequence[str]) -> ValueRefs:
        """Prepared references of inputs for :meth:`set_real` / :meth:`exchange`."""
        for n in names:
            v = self._real(n)
            if v.causality != "input":
                raise FMUError(f"{self.path.name}: {n!r} is {_article(v.causality)}, not an input")
        return self._refs(names)

    def output_refs(self, names: Sequence[str]) -> ValueRefs:
        """Prepared references of readable variables (outputs, locals, parameters) for :meth:`get_real`."""
        return self._refs(names)

    def _refs(self, names: Sequence[str]) -> ValueRefs:
        """References of real scalars and array elements (arrays are exchanged whole)."""
        infos = [self._real(n) for n in names]
        if not any(v.array for v in infos):
            return ValueRefs(names, [v.value_reference for v in infos])
        vrs: list[int] = []
        sizes: list[int] = []
        offset: dict[int, int] = {}
        positions = []
        for v in infos:
            vr = v.value_reference
            if vr not in offset:
                offset[vr] = sum(sizes)
                vrs.append(vr)
                sizes.append(len(self._array_starts[vr]) if v.array else 1)
            positions.append(offset[vr] + max(v.element, 0))
        return ValueRefs(names, vrs, sizes, positions)

    def set_real(self, refs: ValueRefs, values) -> None:
        """Set the variables of ``refs`` to ``values`` (a sequence of refs.n floats)."""
        if refs.positions is not None:  # arrays: the elements not named keep their last values
            self._set_arrays(refs, values)
            return
        refs.values[:] = values
        if self.fmi_version == 2:
            status = self._c_set(self._component, refs._vr_ptr, refs._n, refs._val_ptr)
        else:
            status = self._c_set(self._component, refs._vr_ptr, refs._n, refs._val_ptr, refs._nv)
        if status > _WARNING:
            self._fail("set", status)

    def _set_arrays(self, refs: ValueRefs, values) -> None:
        buf = refs._buf
        for vr, o, s in refs.segments:
            if vr in self._array_values:
                buf[o : o + s] = self._array_values[vr]
        buf[refs.positions] = values
        refs.values[:] = values
        status = self._c_set(self._component, refs._vr_ptr, refs._n, refs._val_ptr, refs._nv)
        if status > _WARNING:
            self._fail("set", status)
        for vr, o, s in refs.segments:
            if vr in self._array_values:
                self._array_values[vr] = buf[o : o + s].copy()

    def get_real(self, refs: ValueRefs) -> np.ndarray:
        """Values of the variables of ``refs`` (a new array)."""
        if self.fmi_version == 2:
            status = self._c_get(self._component, refs._vr_ptr, refs._n, refs._val_ptr)
        else:
            status = self._c_get(self._component, refs._vr_ptr, refs._n, refs._val_ptr, refs._nv)
        if status > _WARNING:
            self._fail("get", status)
        if refs.positions is not None:
            return refs._buf[refs.positions]
        return refs.values.copy()

    def exchange(self, inputs: ValueRefs, values, dt: float, outputs: ValueRefs) -> np.ndarray:
        """One controller step: set inputs, advance ``dt``, return outputs; the closed loop's hot path."""
        if self._state != "initialized":
            self._require_initialized()
        self.set_real(inputs, values)
        self._step(dt)
        return self.get_real(outputs)

    # -- internals -----------------------------------------------------------------------------------

    def _step(self, dt: float) -> None:
        if self.fmi_version == 2:
            status = self._c_step(self._component, self.time, dt, 1)
        else:
            f = self._flag_ptrs
            status = self._c_step(self._component, self.time, dt, True, f[0], f[1], f[2], self._last_ptr)
        if status > _WARNING:
            self._fail("doStep", status, time=self.time)
        self.time += dt
        if self.fmi_version == 3 and self._flags[1]:
            self._state = "failed"
            raise SimulationError(
                f"{self.path.name}: the FMU asked to terminate the simulation at t = {self.time:g} s",
                fmu=self.path.name, time=self.time, status="terminateSimulation",
            )

    def _status_name(self, status: int) -> str:
        names = _STATUS2 if self.fmi_version == 2 else _STATUS3
        return names[status] if 0 <= status < len(names) else f"status {status}"

    def _last_message(self) -> str:
        return f": {self._messages[-1]}" if self._messages else ""

    def _fail(self, what: str, status: int, time: float | None = None):
        t = self.time if time is None else time
        self._state = "fatal" if status >= _FATAL else "failed"
        raise SimulationError(
            f"{self.path.name}: {what} returned {self._status_name(status)} at t = {t:g} s{self._last_message()}",
            fmu=self.path.name, time=t, status=self._status_name(status),
        )

    def _check(self, status: int, what: str) -> None:
        if status > _WARNING:
            self._fail(what, status)

    def _require_open(self) -> None:
        if self._fmu is None:
            raise FMUError(f"{self.path.name}: the plant session is closed")

    def _require_initialized(self) -> None:
        self._require_open()
        if self._state == "instantiated":
            raise FMUError(f"{self.path.name}: initialise first (setup() or initialize())")
        if self._state in ("failed", "fatal"):
            raise FMUError(f"{self.path.name}: the previous run failed; call setup() to start a new run")


def check_exchangeable(label: str, name: str, v: VariableInfo, role: str = "") -> VariableInfo:
    """``v`` if calib can read and write it (a Float64/Real scalar or array element); else one line why."""
    what = f"{role} {name!r}" if role else repr(name)
    if v.is_array:
        elements = _element_names(name, v.shape)
        listed = f"{elements[0]} .. {elements[-1]}" if len(elements) > 1 else elements[0]
        hint = f"; name its elements ({listed})" if v.is_real else ""
        raise FMUError(f"{label}: {what} is an array {v.type_label}{hint}")
    if not v.is_real:
        kind = f"an element of the array {v.array!r} of type {v.type}" if v.array else f"a {v.type} variable"
        raise FMUError(f"{label}: {what} is {kind}; calib exchanges Float64 (FMI 3) and Real (FMI 2) values only")
    return v


def _article(causality: str) -> str:
    return {"input": "an input", "output": "an output", "parameter": "a parameter", "local": "a local variable",
            "independent": "the independent variable", "calculatedParameter": "a calculated parameter"}.get(
        causality, causality)


def _is_number(x) -> bool:
    try:
        float(x)
    except (TypeError, ValueError):
        return False
    return True
