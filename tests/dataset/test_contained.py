"""Every family that is not a formula runs its experiments where they can be killed: a hang is a
'timeout' failure, an abort 'fmu crashed (signal 6, SIGABRT)', and the sweep goes on. Uses the
faulty family in faulty_family.py (a user's factory, not an FMU calib built)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calib.dataset import SweepSettings, load_dataset, run_sweep
from calib.errors import ConfigError, DataError
from calib.optim.base import experiment
from calib.problems import resolve_family
from calib.problems.contained import ContainedFamily, adaptive_timeout

from faulty_family import write_plan


def _faulty(tmp_path, **extra):
    return {"name": "faulty_family:make", "options": {"marker_dir": str(tmp_path), "delay": 0.0, **extra}}


def test_a_factory_family_runs_in_a_child_and_gives_what_it_gives_in_process(tmp_path):
    contained = resolve_family(_faulty(tmp_path))
    local = resolve_family(_faulty(tmp_path, isolate=False))
    assert contained.isolated and not local.isolated and local.spec["options"]["isolate"] is False
    x, theta = np.array([0.2, -0.4]), np.array([0.0, 0.3])
    assert contained.evaluate(x, theta).value == local.evaluate(x, theta).value == pytest.approx(0.1 ** 2 + 0.7 ** 2)
    # Its spec rebuilds it (workers do) and says only what the user set.
    assert resolve_family(contained.spec).spec == contained.spec
    assert "isolate" not in contained.spec["options"] and "timeout" not in contained.spec["options"]
    # The timeout follows the measured speed once an experiment has run.
    assert contained.experiment_timeout() == adaptive_timeout(contained._slowest) < adaptive_timeout(None)


def test_a_hang_is_a_timeout_and_an_abort_a_crash_each_one_failed_experiment(tmp_path):
    family = resolve_family(_faulty(tmp_path, timeout=0.5))
    x = np.zeros(2)
    hang = experiment(lambda: family.evaluate(x, np.array([10.0, 0.0])))
    assert not hang.ok and hang.reason.startswith("timeout: faulty_family:make gave no result within 0.5 s")
    assert hang.attempts == 3  # a timeout is transient: retried twice, then recorded
    abort = experiment(lambda: family.evaluate(x, np.array([11.0, 0.0])))
    assert not abort.ok and abort.reason == "SimulationError: fmu crashed (signal 6, SIGABRT) in faulty_family:make"
    # The family goes on: the next experiment runs in a new child.
    fine = experiment(lambda: family.evaluate(x, np.array([0.0, 0.5])))
    assert fine.ok and fine.value == pytest.approx(0.5)


def test_a_sweep_records_hangs_and_aborts_and_finishes_every_plant(tmp_path):
    plan = write_plan(tmp_path / "plan.csv", [(10, 0.1), (11, 0.2), (0, 0.3)])
    out = tmp_path / "run"
    settings = SweepSettings(optimizer="random", budget=2, keep=2)
    summary = run_sweep(_faulty(tmp_path, timeout=0.3), out, plan="table", plan_file=plan, settings=settings, workers=1)
    assert (summary.done, summary.failed) == (3, 0)
    data = load_dataset(out)
    by = {i: rows for i, rows in data.groupby("instance")}
    assert not by[0]["ok"].any() and by[0]["reason"].str.startswith("timeout:").all()
    assert not by[1]["ok"].any() and by[1]["reason"].str.contains(r"fmu crashed \(signal 6, SIGABRT\)").all()
    assert by[2]["ok"].all() and len(by[2]) == 2
    # The timeout says how the experiments ran, not what they computed: a resume with another
    # timeout is the same sweep, and one with other options is not.
    again = run_sweep(_faulty(tmp_path, timeout=5.0), out, plan="table", plan_file=plan, settings=settings, workers=1)
    assert again.done == 3
    with pytest.raises(DataError, match="different sweep"):
        run_sweep(_faulty(tmp_path, delay=0.01), out, plan="table", plan_file=plan, settings=settings, workers=1)


@pytest.mark.parametrize(("options", "message"), [
    ({"timeout": "abc"}, "option timeout must be positive seconds, got 'abc'"),
    ({"timeout": -1}, "option timeout must be positive seconds, got -1"),
    ({"isolate": "yes"}, "option isolate must be true or false, got 'yes'"),
    ({"isolate": False, "timeout": 3}, "timeout=3 needs experiments in a child process; drop isolate=false"),
])
def test_bad_operational_options_are_one_line_errors(tmp_path, options, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        resolve_family(_faulty(tmp_path, **options))


def test_a_formula_family_stays_in_process_unless_given_a_timeout():
    assert not isinstance(resolve_family("rosenbrock", {"n": 3}), ContainedFamily)
    timed = resolve_family("rosenbrock", {"n": 3, "timeout": 10})
    assert isinstance(timed, ContainedFamily)
    x = np.full(3, 0.5)
    theta = timed.sample_theta(1, 0)[0]
    got = timed.evaluate(x, theta)
    want = resolve_family("rosenbrock", {"n": 3}).values(x[None], theta)[0]
    assert math.isclose(float(getattr(got, "value", got)), float(want))


def test_a_toml_family_takes_isolate_false_and_its_spec_keeps_it():
    from pathlib import Path

    toml = str(Path(__file__).parents[1] / "data" / "dcmotor_speed.toml")
    local = resolve_family(toml, {"isolate": False})
    assert local.isolated is False and local.spec["options"]["isolate"] is False
    assert resolve_family(local.spec).isolated is False  # what a worker rebuilds
    assert resolve_family(toml).isolated is True and "isolate" not in resolve_family(toml).spec["options"]
    with pytest.raises(ConfigError, match="needs experiments in a child process"):
        resolve_family(toml, {"isolate": False, "timeout": 5})


def test_a_process_keeps_a_few_children_and_an_evicted_one_starts_again(tmp_path):
    from calib.problems.contained import KEEP_CHILDREN

    x, theta = np.zeros(2), np.array([0.0, 0.5])
    families = [resolve_family(_faulty(tmp_path / str(k))) for k in range(KEEP_CHILDREN + 1)]
    for family in families:
        assert family.evaluate(x, theta).value == pytest.approx(0.5)
    first, last = families[0]._worker[0], families[-1]._worker[0]
    assert first._proc is None and last._proc.poll() is None  # the oldest was stopped, the newest runs
    assert families[0].evaluate(x, theta).value == pytest.approx(0.5)  # and starts again when used
    assert first._proc.poll() is None


def test_a_parallel_sweep_leaves_no_temporary_folders(tmp_path):
    # Pool workers leave through os._exit, which skips atexit: each used to leave its child's
    # folder (with the child's FMU extraction) in the temporary directory, one per worker and run.
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    script = (
        "from calib.dataset import SweepSettings, run_sweep\n"
        "from faulty_family import write_plan\n"
        "from pathlib import Path\n"
        "if __name__ == '__main__':\n"
        f"    root = Path({str(tmp_path)!r})\n"
        "    plan = write_plan(root / 'plan.csv', [(0, 0.1), (0, 0.2), (0, 0.3)])\n"
        "    spec = {'name': 'faulty_family:make', 'options': {'marker_dir': str(root), 'delay': 0.0}}\n"
        "    s = run_sweep(spec, root / 'run', plan='table', plan_file=plan, workers=2,\n"
        "                  settings=SweepSettings(optimizer='random', budget=2, keep=2))\n"
        "    assert s.done == 3, s\n"
    )
    (tmp_path / "sweep.py").write_text(script)
    done = subprocess.run([sys.executable, str(tmp_path / "sweep.py")], env=dict(os.environ, TMPDIR=str(tmp)),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert len(load_dataset(tmp_path / "run").groupby("instance")) == 3
    assert sorted(p.name for p in tmp.iterdir() if p.name.startswith("calib-")) == []


def test_a_child_whose_parent_was_killed_removes_its_own_folder(tmp_path):
    import signal
    import time

    script = (
        "import sys, time\n"
        "from calib.plant.isolated import IsolatedWorker\n"
        "w = IsolatedWorker('builtins:dict')\n"
        "w.ensure_started()\n"
        "print(w._tmp, flush=True)\n"
        "time.sleep(600)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ, TMPDIR=str(tmp_path)))
    try:
        folder = Path(parent.stdout.readline().strip())
        assert folder.is_dir() and folder.parent == tmp_path
    finally:
        parent.send_signal(signal.SIGKILL)  # no finalizer of the parent runs
        parent.wait()
    deadline = time.monotonic() + 20
    while folder.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not folder.exists()
