"""Build the hand-written test FMUs of this folder with gcc (for tests/conftest.py).

Each FMU is one model header compiled into one FMI shell, zipped with its model description.
They are not made by calib's toolchain, which is the point: they stand for the FMUs users bring.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

# name: (FMI version, model header, description template, extra gcc defines, co-simulation attributes, step)
FMUS: dict[str, tuple[int, str, str, tuple[str, ...], str, str]] = {
    "Oscillator2": (2, "oscillator.h", "oscillator2.xml", (), "", "0.001"),
    "Oscillator3": (3, "oscillator.h", "oscillator3.xml", (), "", "0.001"),
    # A fixed 10 ms internal step, declared as FMI 3 says (fixedInternalStepSize).
    "FixedStep3": (3, "oscillator.h", "oscillator3.xml", ("FIXED_STEP=0.01",), 'fixedInternalStepSize="0.01"', "0.01"),
    "Abort2": (2, "oscillator.h", "oscillator2.xml", ("BEHAVIOUR_ABORT",), "", "0.001"),
    "Hang2": (2, "oscillator.h", "oscillator2.xml", ("BEHAVIOUR_HANG",), "", "0.001"),
    "Decay2": (2, "decay.h", "decay2.xml", (), "", "0.001"),
    "Arrays3": (3, "arrays.h", "arrays3.xml", (), "", "0.001"),
}


def build(name: str, folder: Path) -> Path:
    """Compile FMU ``name`` into ``folder``/``name``.fmu and return its path."""
    import fmpy

    version, header, template, defines, cosim, step = FMUS[name]
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("gcc is needed to build the test FMUs")
    folder.mkdir(parents=True, exist_ok=True)
    library = folder / f"{name}{fmpy.sharedLibraryExtension}"
    shell = HERE / f"fmi{version}_shell.c"
    include = Path(fmpy.__file__).parent / "c-code"
    cmd = [gcc, "-shared", "-fPIC", "-O1", f"-I{include}", f"-I{HERE}", f'-DMODEL_HEADER="{header}"',
           *(f"-D{d}" for d in defines), "-o", str(library), str(shell), str(HERE / f"fmi{version}_stubs.c"), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    xml = (HERE / template).read_text()
    xml = xml.replace("@NAME@", name).replace("@IDENTIFIER@", name).replace("@COSIM@", cosim).replace("@STEP@", step)
    platform = fmpy.platform if version == 2 else fmpy.platform_tuple
    target = folder / f"{name}.fmu"
    with zipfile.ZipFile(target, "w") as zf:
        zf.writestr("modelDescription.xml", xml)
        zf.write(library, f"binaries/{platform}/{name}{fmpy.sharedLibraryExtension}")
        for source in (shell, HERE / f"fmi{version}_stubs.c", HERE / "model.h", HERE / "integrate.h", HERE / header):
            zf.write(source, f"sources/{source.name}")
    library.unlink()
    return target


def build_all(folder: Path) -> dict[str, Path]:
    return {name: build(name, folder) for name in FMUS}
