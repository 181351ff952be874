"""The family driver and its table: one failure policy, best-so-far over successes only."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import ConfigError, SimulationError
from calib.history import best_row, drive, frame
from calib.optim import make_optimizer
from calib.problems.base import BaseFamily, DeclaredFamily, Evaluation
from calib.space import Space


class Flaky(BaseFamily):
    """f = x^2; x > 0.5 crashes the simulation, x < -0.8 returns NaN, x in (0.3, 0.5] a failed
    Evaluation with its own (low) value."""

    name = "flaky"
    failure_value = 7.0

    def __init__(self):
        self.x_space = Space.box(["x"], [-1.0], [1.0])
        self.theta_space = Space.box(["t"], [0.0], [1.0])

    @property
    def spec(self):
        return {"name": "flaky"}

    def evaluate(self, x, theta, seed=0):
        if x[0] > 0.5:
            raise SimulationError("fell over", fmu="flaky", time=1.0)
        if x[0] < -0.8:
            return float("nan")
        if x[0] > 0.3:
            return Evaluation(-5.0, False, "stopped early", {"t_stop": 1.0})
        return Evaluation(float(x[0] ** 2), True, "", {"t_stop": 2.0})


def test_failures_are_rows_with_reasons_and_never_the_best():
    fam = Flaky()
    opt = make_optimizer("stored", [-1.0], [1.0], points=[[0.2], [0.9], [-0.9], [0.4], [0.1]])
    h = frame(drive(opt, fam, [0.5], 5), fam.x_space.names, "stored")
    assert h["ok"].tolist() == [True, False, False, False, True]
    assert h["reason"].tolist() == ["", "SimulationError: fell over", "objective returned nan", "stopped early", ""]
    # Penalised values: the family's failure value where it gave none, its own value otherwise.
    np.testing.assert_allclose(h["f"], [0.04, 7.0, 7.0, -5.0, 0.01])
    np.testing.assert_allclose(h["best_so_far"], [0.04, 0.04, 0.04, 0.04, 0.01])
    assert best_row(h)["x.x"] == 0.1 and h["info.t_stop"].tolist()[0] == 2.0


def test_a_configuration_error_is_not_data():
    class Broken(Flaky):
        def evaluate(self, x, theta, seed=0):
            raise ConfigError("misspelled key 'T_exq'")

    with pytest.raises(ConfigError, match="T_exq"):
        drive(make_optimizer("random", [-1.0], [1.0]), Broken(), [0.5], 3)


def test_a_factory_object_returning_floats_is_a_family():
    class Plain:
        x_space = Space.box(["x"], [-1.0], [1.0])
        theta_space = Space.box(["t"], [0.0], [1.0])
        spec = {"name": "plain"}

        def evaluate(self, x, theta, seed=0):
            return float((x[0] - theta[0]) ** 2)

    fam = DeclaredFamily(Plain())
    assert not fam.vectorised and not fam.closed_loop and fam.warm_start is None
    r = drive(make_optimizer("glis", [-1.0], [1.0], seed=1, n_initial=4), fam, [0.3], 8)
    assert r.ok.all() and r.best_f < 0.05


def test_vectorised_families_evaluate_whole_populations():
    from calib.problems.rosenbrock import RosenbrockFamily

    fam = RosenbrockFamily(3)
    theta = fam.sample_theta(1, 0)[0]
    r = drive(make_optimizer("de", fam.x_space.lower, fam.x_space.upper, seed=0), fam, theta, 600)
    assert len(r.F) == 600 and r.ok.all()
    np.testing.assert_allclose(r.F, fam.values(r.X, theta))


def test_a_factory_object_without_a_spec_is_rebuilt_from_how_it_was_built(monkeypatch, tmp_path):
    # The README's factory: theta_space, x_space, sample_theta, evaluate, and nothing else.
    (tmp_path / "plain_factory.py").write_text(
        "from calib.space import Space\n"
        "class Plain:\n"
        "    x_space = Space.box(['x'], [-1.0], [1.0])\n"
        "    theta_space = Space.box(['t'], [0.0], [1.0])\n"
        "    def __init__(self, scale=1.0):\n"
        "        self.scale = scale\n"
        "    def evaluate(self, x, theta, seed=0):\n"
        "        return self.scale * float((x[0] - theta[0]) ** 2)\n"
        "def make(scale=1.0):\n"
        "    return Plain(scale)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from calib.problems import resolve_family

    fam = resolve_family("plain_factory:make", {"scale": 3.0, "isolate": False})
    assert fam.spec == {"name": "plain_factory:make", "options": {"scale": 3.0, "isolate": False}}
    again = resolve_family(fam.spec)  # what a worker process does
    assert again.evaluate(np.array([0.5]), np.array([0.0])) == pytest.approx(0.75)  # the user's float
    # Built in the library without a spec, a worker could not rebuild it: said in one line when asked.
    bare = DeclaredFamily(again.inner.obj)
    with pytest.raises(ConfigError, match="has no spec: say how a worker rebuilds it"):
        bare.spec


def test_a_factory_objects_evaluate_may_leave_out_the_seed_and_a_wrong_one_is_refused():
    class NoSeed:
        x_space = Space.box(["x"], [-1.0], [1.0])
        theta_space = Space.box(["t"], [0.0], [1.0])
        spec = {"name": "noseed"}

        def evaluate(self, x, theta):  # a plant without noise
            return float((x[0] - theta[0]) ** 2)

    r = drive(make_optimizer("glis", [-1.0], [1.0], seed=1, n_initial=4), DeclaredFamily(NoSeed()), [0.3], 8)
    assert r.ok.all() and r.best_f < 0.05

    class OneArgument(NoSeed):
        def evaluate(self, x):
            return 0.0

    with pytest.raises(ConfigError, match=r"OneArgument.evaluate must take \(x, theta\) or \(x, theta, seed\); "
                                          r"it takes \(x\)"):
        DeclaredFamily(OneArgument())


class Counting(Flaky):
    calls = 0

    def evaluate(self, x, theta, seed=0):
        self.calls += 1
        return super().evaluate(x, theta, seed)


def _glis(seed=3):
    return lambda: make_optimizer("glis", [-1.0], [1.0], seed=seed, n_initial=3)


def test_an_experiment_log_resumes_a_search_and_keeps_only_its_valid_prefix(tmp_path):
    from calib.history import ExperimentLog

    fam, theta = Flaky(), np.array([0.5])
    whole = drive(_glis()(), fam, theta, 10)
    path = tmp_path / "log.jsonl"
    ExperimentLog(path).drive(_glis(), fam, theta, 6)
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + 6 and (~whole.ok[:6]).any()  # the key, then every experiment, failures too
    # A kill during a write tears the last line; corruption after it is not trusted either.
    path.write_text("\n".join(lines[:5]) + "\n" + lines[5][:20] + "\n" + lines[6] + "\n")
    assert len(ExperimentLog(path, {"plant": 1})) == 0  # another search's key: never replayed
    path.write_text("\n".join(lines[:5]) + "\n" + lines[5][:20] + "\n" + lines[6] + "\n")
    log = ExperimentLog(path)
    assert len(log) == 4 and len(path.read_text().splitlines()) == 5
    counting = Counting()
    resumed = log.drive(_glis(), counting, theta, 10)
    assert counting.calls == 6 and len(path.read_text().splitlines()) == 11
    np.testing.assert_array_equal(resumed.X, whole.X)
    np.testing.assert_array_equal(resumed.F, whole.F)
    assert list(resumed.reasons) == list(whole.reasons)


def test_a_log_of_another_search_is_discarded_and_a_vectorised_formula_keeps_none(tmp_path):
    from calib.history import ExperimentLog
    from calib.problems.rosenbrock import RosenbrockFamily

    fam, theta = Flaky(), np.array([0.5])
    path = tmp_path / "log.jsonl"
    ExperimentLog(path).drive(_glis(seed=1), fam, theta, 5)
    other = ExperimentLog(path).drive(_glis(seed=2), fam, theta, 7)  # seed 2 asks other points
    np.testing.assert_array_equal(other.X, drive(_glis(seed=2)(), fam, theta, 7).X)
    assert len(path.read_text().splitlines()) == 1 + 7  # rewritten by the search that ran
    # DE on a formula evaluates whole populations, cheaper than their record: no log.
    rosen = RosenbrockFamily(3)
    formula = tmp_path / "formula.jsonl"
    r = ExperimentLog(formula).drive(lambda: make_optimizer("de", rosen.x_space.lower, rosen.x_space.upper, seed=0),
                                     rosen, rosen.sample_theta(1, 0)[0], 60)
    assert len(r.F) == 60 and not formula.exists()
    blocked = tmp_path / "file"
    blocked.write_text("")
    unreachable = ExperimentLog(blocked / "log.jsonl").drive(_glis(), fam, theta, 4)  # runs without a log
    assert len(unreachable.F) == 4


def test_extras_a_table_and_a_log_cannot_hold_alike_are_not_kept_and_the_log_replays_the_rest(tmp_path):
    from calib.history import ExperimentLog

    class Odd(Flaky):
        def evaluate(self, x, theta, seed=0):
            out = super().evaluate(x, theta, seed)
            if isinstance(out, Evaluation) and out.ok:
                return Evaluation(out.value, True, "", {"tag": b"raw", "z": 1j, "n": np.int64(3), "s": "a", "b": True, 3: 1.5})
            return out

    path = tmp_path / "log.jsonl"
    result = ExperimentLog(path).drive(_glis(), Odd(), np.array([0.5]), 8)
    kept = {k for e in result.extra.values() for k in e if k.startswith("info.")}
    assert kept >= {"info.n", "info.s", "info.b", "info.3"} and not kept & {"info.tag", "info.z"}
    assert len(path.read_text().splitlines()) == 1 + 8  # every experiment logged
    counting = Counting()
    again = ExperimentLog(path).drive(_glis(), counting, np.array([0.5]), 8)
    assert counting.calls == 0
    assert again.extra == result.extra  # a replayed extra is what it was


class Interrupting(Counting):
    """Counting, with a Ctrl-C at the experiment numbered ``stop_at`` (1-based)."""

    def __init__(self, stop_at=None):
        super().__init__()
        self.stop_at = stop_at

    def evaluate(self, x, theta, seed=0):
        if self.calls + 1 == self.stop_at:
            raise KeyboardInterrupt
        return super().evaluate(x, theta, seed)


@pytest.mark.parametrize(("name", "budget", "stop_at"), [("de", 40, 23), ("nelder-mead", 70, 58)])
def test_a_driven_optimiser_interrupted_replays_its_log_and_goes_on(tmp_path, name, budget, stop_at):
    from calib.history import ExperimentLog

    def build():
        return make_optimizer(name, [-1.0], [1.0], seed=4)

    theta = np.array([0.5])
    whole = drive(build(), Flaky(), theta, budget)
    assert (~whole.ok[:stop_at - 1]).any()  # failures are replayed as failures
    path = tmp_path / "log.jsonl"
    with pytest.raises(KeyboardInterrupt):
        ExperimentLog(path).drive(build, Interrupting(stop_at=stop_at), theta, budget)
    log = ExperimentLog(path)
    assert len(log) == stop_at - 1
    counting = Counting()
    resumed = log.drive(build, counting, theta, budget)
    assert counting.calls == budget - (stop_at - 1) and len(path.read_text().splitlines()) == 1 + budget
    np.testing.assert_array_equal(resumed.X, whole.X)
    np.testing.assert_array_equal(resumed.F, whole.F)
    assert list(resumed.reasons) == list(whole.reasons)
    # Another seed's library loop asks other points: its log is discarded, the search runs afresh.
    other = ExperimentLog(path).drive(lambda: make_optimizer(name, [-1.0], [1.0], seed=5), Flaky(), theta, budget)
    np.testing.assert_array_equal(other.X, drive(make_optimizer(name, [-1.0], [1.0], seed=5), Flaky(), theta, budget).X)
