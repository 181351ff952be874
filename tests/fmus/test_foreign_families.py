"""TOML families over FMUs that calib's toolchain did not make (hand-written C, FMI 2 and 3).

Each experiment runs in a child process with a timeout: a hanging FMU is an ExperimentTimeout, an
aborting one "fmu crashed (signal 6, ...)", and the family goes on with the next experiment.
Everything that would fail every experiment is refused when the family is built.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from calib.errors import ConfigError, ExperimentTimeout, FMUError, SimulationError
from calib.problems.toml_family import TomlFamily, family_from_toml


def _family(families, tmp_path, fmu, text=None, edits=(), **options):
    # An explicit timeout skips the speed probe (its own test measures it).
    path = families.write(tmp_path, fmu, text or families.OSCILLATOR, tuple(edits))
    return family_from_toml(path, **{**families.TIMING, "timeout": 120, **options})


@pytest.mark.slow
def test_fmi2_and_fmi3_run_alike_with_outputs_that_share_a_state(families, foreign_fmus, tmp_path):
    # y = x and s = x + v: C = [[1, 0], [1, 1]], which the MPC's QP data used to refuse.
    fam2 = _family(families, tmp_path, foreign_fmus["Oscillator2"])
    fam3 = _family(families, tmp_path, foreign_fmus["Oscillator3"])
    theta = fam2.default_theta
    _, _, C, _ = TomlFamily(fam2.path, isolated=False, **families.TIMING).linear_model(theta, 0.02)
    np.testing.assert_allclose(C, [[1.0, 0.0], [1.0, 1.0]], atol=1e-6)
    a, b = fam2.evaluate(fam2.default_x, theta, seed=1), fam3.evaluate(fam3.default_x, theta, seed=1)
    assert a.ok and b.ok and a.value == b.value
    res = fam3.experiment(fam3.default_x, theta, seed=1)
    assert res.cost["stop_reason"] == "" and abs(res.y_true[-10:, 0] - 1.0).max() < 0.05  # tracks y = 1


def test_a_hang_is_a_timeout(families, foreign_fmus, tmp_path):
    hang = _family(families, tmp_path, foreign_fmus["Hang2"], timeout=1.5)
    with pytest.raises(ExperimentTimeout, match="timeout: Hang2.fmu gave no result within 1.5 s") as err:
        hang.evaluate(hang.default_x, hang.default_theta)
    assert err.value.reason == "timeout"


@pytest.mark.slow
def test_an_abort_is_a_crash_and_the_family_goes_on(families, foreign_fmus, tmp_path):
    abort = _family(families, tmp_path, foreign_fmus["Abort2"], timeout=30)
    with pytest.raises(SimulationError, match=r"fmu crashed \(signal 6, SIGABRT\)"):
        abort.evaluate(abort.default_x, abort.default_theta)
    with pytest.raises(SimulationError, match=r"fmu crashed \(signal 6"):  # a new child, the same crash
        abort.evaluate(abort.default_x, abort.default_theta)
    good = _family(families, tmp_path, foreign_fmus["Oscillator2"])
    assert good.evaluate(good.default_x, good.default_theta).ok


def test_the_timeout_comes_from_toml_or_option_or_the_measured_speed(families, foreign_fmus, tmp_path):
    with_timeout = families.write(tmp_path, foreign_fmus["Oscillator2"], edits=[("T_exp = 1.0", "T_exp = 1.0\ntimeout = 7")])
    assert family_from_toml(with_timeout, **families.TIMING).experiment_timeout() == 7.0
    assert family_from_toml(with_timeout, timeout=2, **families.TIMING).experiment_timeout() == 2.0  # the override
    assert _family(families, tmp_path, foreign_fmus["Oscillator2"], timeout=3).experiment_timeout() == 3.0
    derived = family_from_toml(families.write(tmp_path, foreign_fmus["Oscillator2"]), **families.TIMING).experiment_timeout()
    assert 30.0 + 20.0 * 1.0 <= derived < 30.0 + 20.0 * 1.0 * 50  # 30 s + 20 T_exp (1 + measured s/s)
    with pytest.raises(ConfigError, match="timeout must be positive"):
        family_from_toml(families.write(tmp_path, foreign_fmus["Oscillator2"],
                                        edits=[("T_exp = 1.0", "T_exp = 1.0\ntimeout = -1")]))


def test_a_fixed_internal_step_makes_ts_a_multiple_of_it(families, foreign_fmus, tmp_path):
    from calib.control.fmu_linear import linearise_fmu

    fam = _family(families, tmp_path, foreign_fmus["FixedStep3"])
    assert fam.internal_step == 0.01
    assert fam.x_space.lower[fam.x_space.names.index("Ts")] == 0.01
    assert [fam.sample_time(t) for t in (0.001, 0.015, 0.02, 0.049)] == [0.01, 0.01, 0.02, 0.04]
    res = fam.experiment(fam.default_x, fam.default_theta)
    assert res.cost["stop_reason"] == "" and res.cost["Ts"] == 0.02 and res.cost["internal_step"] == 0.01
    # Over 5 ms the FMU does not move: refused with the step named, or (step unknown) as frozen.
    local = TomlFamily(fam.path, isolated=False, **families.TIMING)
    session = local._session().plant.session
    args = (session, {}, local.state_names, local.state_starts, local.input_names, local.output_names,
            local.x_op, local.u_op)
    with pytest.raises(ConfigError, match="not a whole multiple of the FMU's fixed internal step 0.01 s"):
        linearise_fmu(*args, 0.005, internal_step=0.01)
    with pytest.raises(SimulationError, match=r"did not move over Ts = 0.005 s \(Ad = I, Bd = 0\)"):
        linearise_fmu(*args, 0.005)
    Ad, Bd, _, _ = linearise_fmu(*args, 0.02, internal_step=0.01)
    assert np.any(Bd) and not np.array_equal(Ad, np.eye(2))


def test_fmi3_arrays_are_used_element_by_element(families, foreign_fmus, tmp_path):
    fam = _family(families, tmp_path, foreign_fmus["Arrays3"], text=families.ARRAYS)
    assert fam.theta_space.names == ["g[2]"] and fam.x_space.names[1:3] == ["q_y_y[1]", "q_y_y[3]"]
    res = fam.experiment(fam.default_x, fam.default_theta)
    assert res.cost["stop_reason"] == ""
    # y[3] = x[1] + x[2] tracks 2 while y[1] = x[1] tracks 0.5: both inputs of the array u are driven.
    assert abs(res.y_true[-1, 0] - 0.5) < 0.1 and abs(res.y_true[-1, 1] - 2.0) < 0.2
    with pytest.raises(FMUError, match=r"output 'y' is an array Float64\[3\]; name its elements \(y\[1\] \.\. y\[3\]\)"):
        _family(families, tmp_path, foreign_fmus["Arrays3"], text=families.ARRAYS,
                edits=[('outputs = ["y[1]", "y[3]"]', 'outputs = ["y"]')])


@pytest.mark.parametrize("edit, error, message", [
    (('states = ["x", "v"]', 'states = ["x", "vel"]'), FMUError,
     r"\[model\] states: 'vel' is not a variable of Oscillator2.fmu \(close matches: v"),
    (('state_starts = ["x0", "v0"]', 'state_starts = ["x0", "y"]'), FMUError,
     r"\[model\] state_starts: 'y' .* cannot be set before initialisation"),
    (('outputs = ["y", "s"]', 'outputs = ["y", "der(v)"]'), FMUError,
     r"output 'der\(v\)' is the time derivative of the state 'v'"),
    (("k = { lower = 2.0, upper = 6.0 }", ""), ConfigError, r"family.toml \[plant.theta\]: name at least one"),
    (("N_p = { lower = 5, upper = 40, default = 20 }", "N_p = { lower = 5, upper = 40, default = 50 }"), ConfigError,
     r"\[x\] N_p: default 50 is outside its box \[5, 40\]"),
    (("y = [[0, 0], [0.2, 1.0]]", "y = [0, 0.2, 1.0]"), ConfigError,
     r"\[reference\] y must be a list of \[time, value\] pairs .*; 0 is not a pair"),
    (("y = [[0, 0], [0.2, 1.0]]", "y = [[0, 0], [0.2, 1.0, 3]]"), ConfigError, r"is not a pair"),
    (("y = [[0, 0], [0.2, 1.0]]", "y = [[1, 0], [0.2, 1.0]]"), ConfigError, r"times must not decrease"),
    (("T_exp = 1.0", 'T_exp = "long"'), ConfigError, r"\[experiment\] T_exp must be a number, got 'long'"),
])
def test_mistakes_that_would_fail_every_experiment_are_refused_when_built(families, foreign_fmus, tmp_path, edit,
                                                                         error, message):
    with pytest.raises(error, match=message) as err:
        _family(families, tmp_path, foreign_fmus["Oscillator2"], edits=[edit])
    assert "\n" not in str(err.value)


def test_bad_options_and_plants_without_inputs_are_one_line(families, foreign_fmus, tmp_path):
    with pytest.raises(ConfigError, match="problem option T_exp must be a number, got 'abc'"):
        _family(families, tmp_path, foreign_fmus["Oscillator2"], T_exp="abc")
    decay = families.write(tmp_path, foreign_fmus["Decay2"], 'name = "decay"\n[plant]\nfmu = "{fmu}"\noutputs = ["y"]\n'
                           '[plant.theta]\na = {{ lower = 0.5, upper = 2.0 }}\n[model]\nstates = ["x1", "x2"]\n'
                           'state_starts = ["x1_0", "x2_0"]\n', name="decay.toml")
    with pytest.raises(ConfigError, match=r"decay.toml \[plant\] inputs: the MPC needs at least one FMU input"):
        family_from_toml(decay)


def test_a_binary_that_does_not_load_is_refused_with_the_loaders_words(families, foreign_fmus, tmp_path):
    src = foreign_fmus["Oscillator2"]
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            zout.writestr(item, data[:10] if item.filename.startswith("binaries/") else data)
    with pytest.raises(FMUError, match="cannot load the FMU's binary: .*file too short") as err:
        _family(families, tmp_path, broken)
    assert "calib-fmu-" not in str(err.value)  # the temporary extraction folder is not the message
