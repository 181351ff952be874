"""The plant session on the hand-written FMUs: FMI 3 arrays by element, type messages, load errors."""

from __future__ import annotations

import os
import zipfile

import numpy as np
import pytest

from calib.errors import FMUError
from calib.plant import FMUPlant, PlantConfig


def test_array_elements_are_read_and_written_one_by_one(foreign_fmus):
    with FMUPlant(foreign_fmus["Arrays3"]) as plant:
        assert plant.variables["y"].shape == (3,) and plant.variables["y[2]"].array == "y"
        u, y = plant.input_refs(["u[2]", "u[1]"]), plant.output_refs(["y[3]", "y[1]", "x[2]"])
        plant.setup({"g[2]": 3.0, "x0[1]": 1.0})
        np.testing.assert_array_equal(plant.get(["x[1]", "x[2]", "y[3]", "g[1]", "g[2]"]), [1.0, 0.0, 1.0, 1.0, 3.0])
        for _ in range(500):
            out = plant.exchange(u, [1.0, 0.0], 0.002, y)  # u[2] = 1, u[1] = 0
        # x1' = -x1 / 0.5 from 1; x2' = (3 - x2) / 0.5 from 0; one second each.
        np.testing.assert_allclose(out, [np.exp(-2) + 3 * (1 - np.exp(-2)), np.exp(-2), 3 * (1 - np.exp(-2))], rtol=1e-9)
        plant.reset()  # start values again, the element set before the reset forgotten
        plant.initialize()
        assert plant.get(["g[2]"])[0] == 2.0
        with pytest.raises(FMUError, match=r"'u' is an array Float64\[2\]; name its elements \(u\[1\] \.\. u\[2\]\)"):
            plant.input_refs(["u"])


def test_float32_variables_are_named_for_what_they_are(foreign_fmus, tmp_path):
    src = foreign_fmus["Oscillator3"]
    f32 = tmp_path / "F32.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(f32, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'<Float64 name="u"', b'<Float32 name="u"')
            zout.writestr(item, data)
    config = PlantConfig(f32, ("u",), ("y",))
    with pytest.raises(FMUError, match=r"input 'u' is a Float32 variable; calib exchanges Float64 \(FMI 3\) and Real"):
        config.checked()


def test_a_binary_that_does_not_load_keeps_the_cause_and_the_working_directory(foreign_fmus, tmp_path):
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(foreign_fmus["Oscillator2"]) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, b"" if item.filename.startswith("binaries/") else zin.read(item))
    cwd = os.getcwd()
    with pytest.raises(FMUError, match=r"Broken.fmu: cannot load the FMU's binary: binaries/.*Oscillator2.*: file too short"):
        FMUPlant(broken)
    assert os.getcwd() == cwd  # FMPy leaves it in the binary's folder when loading fails
