"""A sweep or a validation interrupted in the middle of a plant loses at most the experiment it
was running: the same call replays the plant's log of experiments and gives the same rows."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.dataset import SweepSettings, load_dataset, run_sweep
from calib.dataset.store import INFLIGHT, RunStore
from calib.validate import ValidationSettings, validate
from calib_cli.main import app

HERE = Path(__file__).parent
SWEEP = SweepSettings(optimizer="glis", budget=12, keep=4)
VALIDATION = ValidationSettings(plants=2, seed=1000, budget=8, glis_budget=8, reference="de", reference_budget=30,
                                methods=("meta-glis", "glis"), n_initial=3, require_bound=False)
PER_PLANT = 30 + 8 + 8
"""Experiments of one validation plant: DE reference (a driven optimiser), Meta-GLIS, GLIS in x."""
SAME = ["plant", "method", "eval", "f", "ok", "reason", "best_so_far"]


@pytest.fixture
def family(tmp_path, monkeypatch):
    """``spec(name)``: the interrupting family logging its experiments in ``tmp_path/logs/name``."""
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))

    def spec(name: str, delay: float = 0.0) -> dict:
        (tmp_path / "logs" / name).mkdir(parents=True, exist_ok=True)
        return {"name": "interrupting_family:make",
                "options": {"log_dir": str(tmp_path / "logs" / name), "delay": delay, "isolate": False}}

    return spec


def _calls(spec: dict) -> int:
    from interrupting_family import calls

    return calls(spec["options"]["log_dir"])


def _stop_at(spec: dict, n: int) -> None:
    (Path(spec["options"]["log_dir"]) / "stop_at").write_text(str(n))


def test_a_sweep_interrupted_mid_plant_resumes_it_and_gives_the_uninterrupted_dataset(family, tmp_path):
    whole = family("whole")
    run_sweep(whole, tmp_path / "whole", n=3, seed=0, workers=1, settings=SWEEP)
    assert not (tmp_path / "whole" / INFLIGHT).exists() or not any((tmp_path / "whole" / INFLIGHT).iterdir())

    cut = family("cut")
    _stop_at(cut, 12 + 5)  # plant 0 finishes, plant 1 is interrupted after 5 experiments
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cut, tmp_path / "cut", n=3, seed=0, workers=1, settings=SWEEP)
    assert list(RunStore(tmp_path / "cut").finished()) == [0]
    log = tmp_path / "cut" / INFLIGHT / "plant-000001.jsonl"
    assert len(log.read_text().splitlines()) == 1 + 5  # the search's key, then its experiments
    info = CliRunner().invoke(app, ["dataset", "info", str(tmp_path / "cut")])
    assert info.exit_code == 0 and ("in flight when the last session stopped: 1 plant(s) with 5 experiments logged; "
                                    "the same command replays them") in info.output, info.output
    before = _calls(cut)
    summary = run_sweep(cut, tmp_path / "cut", n=3, seed=0, workers=1, settings=SWEEP)
    assert _calls(cut) - before == 3 * 12 - 12 - 5  # the 5 logged experiments are not run again
    assert (summary.evaluations, summary.replayed) == (2 * 12 - 5, 5)  # this session's experiments, and the kept
    assert RunStore(tmp_path / "cut").finished()[1]["replayed"] == 5
    assert not log.exists()  # the plant's part holds them now
    a, b = load_dataset(tmp_path / "whole"), load_dataset(tmp_path / "cut")
    assert (~a["ok"].astype(bool)).any()  # crashed experiments are replayed as failures
    pd.testing.assert_frame_equal(a.drop(columns=[c for c in a if "seconds" in c]),
                                  b.drop(columns=[c for c in b if "seconds" in c]))


def test_a_resumed_sweeps_progress_counts_logged_experiments_as_done_and_not_towards_its_rate(family, tmp_path):
    spec = family("slow", delay=0.25)  # each plant runs for seconds: the sweep reads the heartbeats
    _stop_at(spec, 3)  # plant 0 is interrupted after 3 of its 12 experiments
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "run", n=2, seed=0, workers=1, settings=SWEEP)
    before = _calls(spec)
    states = []
    run_sweep(spec, tmp_path / "run", n=2, seed=0, workers=1, settings=SWEEP,
              progress=lambda s: states.append((s.done, s.logged, s.experiments, s.evaluations + s.running,
                                                _calls(spec) - before)))
    assert states[0] == (0, 3, 3, 0, 0)  # the bar starts at the logged experiments
    assert all(ran <= run for _, _, _, ran, run in states), states  # the rate's count: this session's experiments
    assert any(ran > 0 for done, _, _, ran, _ in states if done < 2), states  # the workers' heartbeats were seen
    assert all(experiments == 3 + ran for done, _, experiments, ran, _ in states if done == 0)
    assert states[-1] == (2, 0, 24, 24 - 3, 24 - 3)


def _model(spec: dict, out: Path) -> Path:
    from calib.embed.fit import train_model

    run_sweep(spec, out / "data", n=6, seed=0, workers=1, settings=SWEEP)
    train_model(out / "data", out / "model", kind="pca", settings={"latent_dim": 1})
    return out / "model"


def test_a_transfer_pass_interrupted_mid_plant_replays_its_logged_experiments(family, tmp_path):
    import shutil

    from calib.dataset.transfer import transfer_optima

    spec = family("transfer")
    run_sweep(spec, tmp_path / "whole", n=4, seed=0, workers=1, settings=SWEEP)
    shutil.copytree(tmp_path / "whole", tmp_path / "cut")
    transfer_optima(tmp_path / "whole", workers=1)
    per_plant = len(pd.read_parquet(tmp_path / "whole" / "parts" / "transfer-000000.parquet"))
    assert per_plant == 3  # the best points of the 3 other plants
    _stop_at(spec, _calls(spec) + per_plant + 2)  # plant 0's transfer finishes, plant 1's after 2 experiments
    with pytest.raises(KeyboardInterrupt):
        transfer_optima(tmp_path / "cut", workers=1)
    before = _calls(spec)
    transfer_optima(tmp_path / "cut", workers=1)
    assert _calls(spec) - before == 4 * per_plant - per_plant - 2
    assert not list((tmp_path / "cut" / INFLIGHT).glob("transfer-*"))
    for i in range(4):
        a, b = (pd.read_parquet(tmp_path / run / "parts" / f"transfer-{i:06d}.parquet") for run in ("whole", "cut"))
        pd.testing.assert_frame_equal(a.drop(columns=[c for c in a if "seconds" in c]),
                                      b.drop(columns=[c for c in b if "seconds" in c]))


def test_a_refine_pass_interrupted_mid_plant_replays_its_logged_experiments(family, tmp_path):
    import shutil

    from calib.dataset.refine import refine_optima
    from calib.embed.fit import train_model

    spec = family("refine")
    run_sweep(spec, tmp_path / "whole", n=4, seed=0, workers=1, settings=SWEEP)
    shutil.copytree(tmp_path / "whole", tmp_path / "cut")
    for run in ("whole", "cut"):  # the same fit, of each copy
        train_model(tmp_path / run, tmp_path / f"model-{run}", kind="pca", settings={"latent_dim": 1})
    before = _calls(spec)
    refine_optima(tmp_path / "whole", tmp_path / "model-whole", budget=6, workers=1)
    assert _calls(spec) - before == 4 * 6
    _stop_at(spec, _calls(spec) + 6 + 2)  # plant 0's refine finishes, plant 1's after 2 experiments
    with pytest.raises(KeyboardInterrupt):
        refine_optima(tmp_path / "cut", tmp_path / "model-cut", budget=6, workers=1)
    assert len((tmp_path / "cut" / INFLIGHT / "refine-000001.jsonl").read_text().splitlines()) == 1 + 2
    before = _calls(spec)
    summary = refine_optima(tmp_path / "cut", tmp_path / "model-cut", budget=6, workers=1)
    assert _calls(spec) - before == 4 * 6 - 6 - 2  # the 2 logged experiments are not run again
    assert (summary.plants, summary.resumed) == (4, 1)
    assert not list((tmp_path / "cut" / INFLIGHT).glob("refine-*"))
    for i in range(4):
        a, b = (pd.read_parquet(tmp_path / run / "parts" / f"refine-{i:06d}.parquet") for run in ("whole", "cut"))
        pd.testing.assert_frame_equal(a.drop(columns=[c for c in a if "seconds" in c]),
                                      b.drop(columns=[c for c in b if "seconds" in c]))


@pytest.fixture
def model(family, tmp_path):
    return _model(family("train"), tmp_path)


def test_a_validation_interrupted_mid_plant_keeps_its_finished_methods_and_experiments(family, model, tmp_path):
    whole = family("whole")
    validate(model, tmp_path / "whole", VALIDATION, problem=whole, workers=1)
    assert _calls(whole) == 2 * PER_PLANT

    cut = family("cut")
    _stop_at(cut, PER_PLANT + 30 + 8 + 3)  # plant 1: the reference and Meta-GLIS done, GLIS after 3
    with pytest.raises(KeyboardInterrupt):
        validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    inflight, = (tmp_path / "cut" / INFLIGHT).glob("plant-00001-*")
    assert sorted(p.name for p in inflight.iterdir()) == ["method-00.parquet", "method-01.parquet", "method-02.jsonl"]
    head, *logged = [json.loads(line) for line in (inflight / "method-02.jsonl").read_text().splitlines()]
    assert set(head) == {"log"} and len(logged) == 3 and all(set(e) >= {"x", "value", "ok", "reason"} for e in logged)
    before = _calls(cut)
    validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    assert _calls(cut) - before == 8 - 3  # only the rest of GLIS in x runs again
    assert not inflight.exists()
    a = pd.read_parquet(tmp_path / "whole" / "history.parquet")
    b = pd.read_parquet(tmp_path / "cut" / "history.parquet")
    assert set(a["method"]) == {"de", "meta-glis", "glis"}
    pd.testing.assert_frame_equal(a[SAME], b[SAME])
    x = [c for c in a if c.startswith("x.")]
    pd.testing.assert_frame_equal(a[x], b[x])


def test_a_driven_reference_interrupted_mid_run_replays_its_logged_experiments(family, model, tmp_path):
    whole = family("whole")
    validate(model, tmp_path / "whole", VALIDATION, problem=whole, workers=1)
    cut = family("cut")
    _stop_at(cut, 12)  # inside plant 0's DE reference: scipy's loop, seeded, asks the same points again
    with pytest.raises(KeyboardInterrupt):
        validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    log, = (tmp_path / "cut" / INFLIGHT).glob("plant-00000-*/method-00.jsonl")
    assert len(log.read_text().splitlines()) == 1 + 12
    before = _calls(cut)
    validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    assert _calls(cut) - before == 2 * PER_PLANT - 12
    a = pd.read_parquet(tmp_path / "whole" / "history.parquet")
    b = pd.read_parquet(tmp_path / "cut" / "history.parquet")
    pd.testing.assert_frame_equal(a[SAME], b[SAME])


def _group(pgid: int) -> list[int]:
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(pid))
    return out


@pytest.mark.timeout(180)
def test_kill_9_of_a_validation_on_two_workers_keeps_the_experiments_its_workers_logged(family, tmp_path):
    """The whole process group (driver, fork server, workers) killed while both plants are in
    flight: the rerun replays what the workers logged and ends with the uninterrupted results."""
    import signal
    import subprocess
    import sys
    import time

    spec = family("slow", delay=0.05)
    model = _model(spec, tmp_path)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "calib", "validate", str(model), "-o", str(out), "-m", "2", "--seed", "1000",
           "--budget", "8", "--glis-budget", "8", "--reference", "glis", "--reference-budget", "8",
           "--method", "stored", "--n-initial", "3", "--no-bound", "--workers", "2"]
    before = _calls(spec)
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    logged = {}
    while time.monotonic() < deadline and proc.poll() is None:
        logged = {p.parent.name: len(p.read_text().splitlines()) - 1 for p in (out / INFLIGHT).glob("plant-*/method-*")
                  if p.suffix == ".jsonl"} if (out / INFLIGHT).is_dir() else {}
        if len(logged) == 2 and min(logged.values()) >= 2:
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 15
    while _group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(logged) == 2 and min(logged.values()) >= 2, f"could not interrupt both plants in flight: {logged}"
    assert not list((out / "parts").glob("plant-*.parquet"))
    killed_run = _calls(spec) - before
    kept = sum(len(pd.read_parquet(p)) for p in (out / INFLIGHT).glob("*/method-*.parquet"))
    for log in (out / INFLIGHT).glob("*/method-*.jsonl"):
        kept += sum(1 for line in log.read_bytes().splitlines(keepends=True) if line.endswith(b"\n")) - 1
    assert 4 <= kept and killed_run - kept <= 2  # at most the experiment each worker was running is lost
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    rerun = _calls(spec) - before - killed_run
    ref = tmp_path / "in-process"
    validate(model, ref, ValidationSettings(plants=2, seed=1000, budget=8, glis_budget=8, reference="glis",
                                            reference_budget=8, methods=("meta-glis", "stored"), n_initial=3,
                                            require_bound=False), workers=1)
    whole = _calls(spec) - before - killed_run - rerun
    assert rerun == whole - kept  # every kept experiment is replayed, none run twice
    a, b = pd.read_parquet(ref / "history.parquet"), pd.read_parquet(out / "history.parquet")
    pd.testing.assert_frame_equal(a[SAME], b[SAME])


def test_methods_kept_for_another_fit_of_the_model_are_not_taken(family, model, tmp_path):
    """The in-flight methods are kept under the validation's key and the model's files: after a
    refit (the validation directory removed by hand, its in-flight copy put back) they are dropped."""
    import shutil

    from calib.embed.fit import train_model

    cut = family("cut")
    _stop_at(cut, PER_PLANT + 30 + 8 + 3)
    with pytest.raises(KeyboardInterrupt):
        validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    kept = tmp_path / "kept"
    shutil.copytree(tmp_path / "cut" / INFLIGHT, kept)
    shutil.rmtree(tmp_path / "cut")
    train_model(tmp_path / "data", model, kind="pca", settings={"latent_dim": 2})  # another fit, same directory
    (tmp_path / "cut").mkdir()
    shutil.copytree(kept, tmp_path / "cut" / INFLIGHT)
    before = _calls(cut)
    validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    assert _calls(cut) - before == 2 * PER_PLANT  # both plants run in full: nothing kept is taken
    assert not (tmp_path / "cut" / INFLIGHT).exists() or not list((tmp_path / "cut" / INFLIGHT).iterdir())


def test_the_cli_says_an_interrupted_validation_resumes_and_what_it_kept(family, model, tmp_path):
    train = family("train")  # the model's own family, which the CLI rebuilds
    cmd = ["validate", str(model), "-o", str(tmp_path / "v"), "-m", "2", "--seed", "1000", "--budget", "8",
           "--glis-budget", "8", "--reference", "de", "--reference-budget", "30", "--n-initial", "3", "--no-bound",
           "--workers", "1"]
    _stop_at(train, _calls(train) + PER_PLANT + 30 + 2)  # plant 1 in its Meta-GLIS
    cut = CliRunner().invoke(app, cmd)
    assert cut.exit_code == 130 and "interrupted: finished work is saved; run the same command again" in cut.output
    before = _calls(train)
    again = CliRunner().invoke(app, cmd)
    assert again.exit_code == 0, again.output
    assert ("resuming the validation in " + str(tmp_path / "v") + ": 1 of 2 plants finished earlier; plants left in "
            "flight go on from their logged experiments") in again.output
    assert _calls(train) - before == PER_PLANT - 30 - 2  # plant 1's reference and 2 experiments kept


def test_a_damaged_kept_method_is_run_again(family, model, tmp_path):
    cut = family("cut")
    _stop_at(cut, PER_PLANT + 30 + 8 + 3)
    with pytest.raises(KeyboardInterrupt):
        validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    inflight, = (tmp_path / "cut" / INFLIGHT).glob("plant-00001-*")
    (inflight / "method-01.parquet").write_bytes(b"PAR1 not a parquet file")
    before = _calls(cut)
    validate(model, tmp_path / "cut", VALIDATION, problem=cut, workers=1)
    assert _calls(cut) - before == 8 + 8 - 3  # Meta-GLIS again, and the rest of GLIS
    whole = family("whole")
    validate(model, tmp_path / "whole", VALIDATION, problem=whole, workers=1)
    a = pd.read_parquet(tmp_path / "whole" / "history.parquet")
    b = pd.read_parquet(tmp_path / "cut" / "history.parquet")
    pd.testing.assert_frame_equal(a[SAME], b[SAME])
