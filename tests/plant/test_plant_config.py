"""The TOML plant section: parsing, unknown keys, and every name checked against the FMU."""

from __future__ import annotations

import textwrap

import pytest

from calib.errors import ConfigError, FMUError
from calib.plant import FMUPlant, PlantConfig


def _toml(tmp_path, fmu, body: str, name: str = "plant.toml"):
    path = tmp_path / name
    path.write_text(f'[plant]\nfmu = "{fmu}"\n' + textwrap.dedent(body))
    return path


CARTPOLE = """
inputs = ["F"]
outputs = ["p", "psi"]
initial_state = { p0 = 0.0, v0 = 0.0, psi0 = 0.1745, w0 = 0.0 }
parameters = { g = 9.81 }
[plant.theta]
M = { lower = 0.5, upper = 2.5 }
L = { lower = 0.3, upper = 1.5, distribution = "uniform" }
"""


def test_cartpole_plant_section(tmp_path, cartpole_fmu):
    config = PlantConfig.from_toml(_toml(tmp_path, cartpole_fmu, CARTPOLE))
    assert config.inputs == ("F",) and config.outputs == ("p", "psi")
    assert config.theta_names == ("M", "L")
    assert [t.unit for t in config.theta] == ["kg", "m"]
    space = config.theta_space()
    assert list(space.lower) == [0.5, 0.3] and list(space.upper) == [2.5, 1.5]
    assert config.initial_state == ("p0", "v0", "psi0", "w0")
    values = config.start_values([1.0, 0.9])
    assert values == {"g": 9.81, "p0": 0.0, "v0": 0.0, "psi0": 0.1745, "w0": 0.0, "M": 1.0, "L": 0.9}
    with FMUPlant(config.fmu) as plant:
        plant.setup(values)
        assert plant.get(["psi", "M", "L"]).tolist() == [0.1745, 1.0, 0.9]


def test_relative_fmu_path_is_relative_to_the_toml(tmp_path, heater_fmu):
    import shutil

    shutil.copy(heater_fmu, tmp_path / "Heater.fmu")
    path = _toml(tmp_path, "Heater.fmu", """
        inputs = ["u.power", "env.T_ambient"]
        outputs = ["sensor.T"]
        initial_state = ["plant.T_start"]
        [plant.theta]
        "plant.gain" = { lower = 1.0, upper = 3.0 }
        "plant.tau" = { lower = 0.1, upper = 2.0 }
        """)
    config = PlantConfig.from_toml(path)
    assert config.fmu == tmp_path / "Heater.fmu"
    assert config.theta_names == ("plant.gain", "plant.tau")
    assert config.initial_values == ()


@pytest.mark.parametrize(
    "body, error, message",
    [
        ('inputs = ["F"]\noutputs = ["p"]\ncolour = "red"\n', ConfigError, r"unknown key\(s\) \['colour'\]"),
        ('inputs = ["F"]\noutputs = []\n', ConfigError, r"'outputs' must name at least one variable"),
        ('inputs = ["F"]\noutputs = ["p"]\n[plant.theta]\nM = { lower = 2.0, upper = 1.0 }\n', ConfigError,
         r"lower must be below upper"),
        ('inputs = ["F"]\noutputs = ["p"]\n[plant.theta]\nM = { lower = 1.0, upper = 2.0, distribution = "normal" }\n',
         ConfigError, r"distribution 'normal' is not supported"),
        ('inputs = ["F"]\noutputs = ["p"]\n[plant.theta]\nM = { low = 1.0, upper = 2.0 }\n', ConfigError,
         r"unknown key\(s\) \['low'\]"),
        ('inputs = ["Force"]\noutputs = ["p"]\n', FMUError, r"input 'Force' is not a variable of the FMU \(close matches: F\)"),
        ('inputs = ["p"]\noutputs = ["psi"]\n', FMUError, r"input 'p' has causality 'output', expected 'input'"),
        ('inputs = ["F"]\noutputs = ["M"]\n', FMUError, r"output 'M' has causality 'parameter'"),
        ('inputs = ["F"]\noutputs = ["p"]\n[plant.theta]\nF = { lower = 0.0, upper = 1.0 }\n', FMUError,
         r"theta parameter 'F' has causality 'input', expected 'parameter'"),
        ('inputs = ["F"]\noutputs = ["p"]\ninitial_state = ["psi"]\n', FMUError,
         r"initial-state variable 'psi' .* cannot be set before initialisation"),
        ('inputs = ["F"]\noutputs = ["p"]\nparameters = { M = "heavy" }\n', ConfigError, r"M must be a finite number"),
        ('inputs = ["F"]\noutputs = ["p"]\nparameters = { M = 1.0 }\n[plant.theta]\nM = { lower = 1.0, upper = 2.0 }\n',
         ConfigError, r"\['M'\] are both theta and fixed parameters"),
    ],
)
def test_bad_plant_sections_are_one_line_errors(tmp_path, cartpole_fmu, body, error, message):
    with pytest.raises(error, match=message) as err:
        PlantConfig.from_toml(_toml(tmp_path, cartpole_fmu, body))
    assert "\n" not in str(err.value)


def test_theta_box_outside_the_variable_range(tmp_path, heater_fmu):
    path = _toml(tmp_path, heater_fmu, """
        inputs = ["u.power"]
        outputs = ["sensor.T"]
        [plant.theta]
        "plant.tau" = { lower = 0.001, upper = 2.0 }
        """)
    with pytest.raises(ConfigError, match=r"theta box of 'plant.tau' \[0.001, 2\] leaves the variable's range \[0.01, 100.0\]"):
        PlantConfig.from_toml(path)


def test_missing_section_and_bad_toml(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[other]\nx = 1\n")
    with pytest.raises(ConfigError, match=r"no \[plant\] section"):
        PlantConfig.from_toml(path)
    path.write_text("[plant\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        PlantConfig.from_toml(path)


def test_unchecked_config_round_trips_to_dict(tmp_path):
    config = PlantConfig.from_dict({"fmu": "x.fmu", "inputs": ["u"], "outputs": ["y"],
                                    "theta": {"k": {"lower": 0, "upper": 1}}}, check=False)
    assert config.to_dict()["theta"] == {"k": {"lower": 0.0, "upper": 1.0, "distribution": "uniform"}}
    with pytest.raises(FMUError, match="FMU file not found"):
        config.checked()


def test_a_plant_without_inputs_is_a_valid_plant(tmp_path, cartpole_fmu):
    # Objectives that tune parameters drive no input; the MPC family refuses such a plant itself.
    config = PlantConfig.from_toml(_toml(tmp_path, cartpole_fmu, 'outputs = ["p"]\n'))
    assert config.inputs == () and config.outputs == ("p",)
