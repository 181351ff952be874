"""Faults during a sweep: crashing and raising plants, kill -9 of the run, a killed Dask
worker, an unwritable run directory and a full disk. Uses the faulty family in faulty_family.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from calib.dataset import SweepSettings, dataset_info, load_dataset, run_sweep
from calib.dataset.store import RunStore

from faulty_family import write_plan

SETTINGS = SweepSettings(optimizer="random", budget=12, keep=5, retries=1)


def _faulty(marker_dir, delay=0.0):
    # In calib's own worker processes (isolate=false): these tests are about the pool surviving a
    # worker that dies. Contained experiments (the default) are tests/dataset/test_contained.py.
    return {"name": "faulty_family:make", "options": {"marker_dir": str(marker_dir), "delay": delay, "isolate": False}}


def _check_rows(data: pd.DataFrame, instances: list[int]) -> None:
    assert sorted(data["instance"].unique()) == instances
    assert not data.duplicated(["instance", "rank"]).any()
    for _, rows in data.groupby("instance"):
        assert rows["rank"].tolist() == list(range(len(rows)))


def test_failed_experiments_and_failed_plants_are_rows_with_reasons(tmp_path):
    plan = write_plan(tmp_path / "plan.csv", [(0, 0.1), (1, 0.2), (2, 0.3), (4, 0.4), (5, 0.5), (6, 0.6), (0, -0.5), (7, 0.7)])
    out = tmp_path / "run"
    summary = run_sweep(_faulty(tmp_path), out, plan="table", plan_file=plan, settings=SETTINGS, workers=2)
    assert (summary.done, summary.failed) == (8, 2)
    data = load_dataset(out)
    _check_rows(data, list(range(8)))
    # An objective that raises is a failed experiment (data), and the search goes on.
    seven = data[data["instance"] == 7]
    assert seven["ok"].tolist() == [True] * 5 + [False]
    assert seven["reason"].iloc[-1] == "RuntimeError: bug after three experiments"
    two = data[data["instance"] == 2]
    assert len(two) == 5 and not two["ok"].any() and (two["f"] == 99.0).all()
    assert (two["reason"] == "RuntimeError: bug in the objective for a=0.3").all()
    # A worker that dies on every attempt fails its plant, after the retries.
    reasons = {i: r for i, r in summary.failed_plants.items()}
    assert sorted(reasons) == [1, 3]
    assert "worker process died 2 times" in reasons[1]  # os._exit on every attempt
    assert "worker process died 2 times" in reasons[3]  # segfault
    for instance in (1, 3):
        row = data[data["instance"] == instance]
        assert len(row) == 1 and not row["ok"].iloc[0] and row["f"].iloc[0] == 99.0
        assert np.isnan(row[["x.x1", "x.x2"]].to_numpy()).all()
    # Mode 5: experiments with x2 > 0.3 failed; they are stored after the ok rows, at 99.
    five = data[data["instance"] == 4]
    ok, bad = five[five["ok"]], five[~five["ok"]]
    assert len(ok) == 5 and len(bad) >= 1
    assert (bad["reason"] == "SimulationError: plant fell over").all() and (bad["f"] == 99.0).all()
    assert (bad["x.x2"] > 0.3).all() and (ok["x.x2"] <= 0.3).all()
    assert bad["rank"].min() == 5
    nan_rows = data[(data["instance"] == 5) & ~data["ok"]]
    assert len(nan_rows) >= 1 and (nan_rows["reason"] == "objective returned nan").all()
    assert ok["info.mode"].tolist() == [5] * 5
    info = dataset_info(out)
    assert info["failed_plants"] == 2
    assert info["experiment_failures"]["SimulationError: plant fell over"] == len(bad)
    journal = {e["instance"]: e for e in RunStore(out).finished().values()}
    assert journal[1]["attempts"] == 2 and journal[1]["status"] == "failed"
    # Every worker death is journaled with the plants that were running, and counted.
    deaths = [e for e in RunStore(out).entries() if e.get("event") == "worker_died"]
    assert deaths and all(e["instances"] for e in deaths) and summary.worker_deaths == len(deaths)
    assert info["worker_deaths"] == len(deaths)
    assert journal[0]["status"] == "ok"


def _group(pgid: int) -> list[int]:
    """Live processes of a process group (zombies excluded)."""
    out = []
    for stat in os.listdir("/proc"):
        if not stat.isdigit():
            continue
        try:
            fields = open(f"/proc/{stat}/stat").read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat))
    return out


def _cli(out, plan, marker, delay):
    return [sys.executable, "-m", "calib", "dataset", "--problem", "faulty_family:make",
            "--problem-option", f"marker_dir={marker}", "--problem-option", f"delay={delay}",
            "--plan", "table", "--plan-file", str(plan), "--optimizer", "random", "--budget", "10",
            "-k", "4", "--workers", "2", "-o", str(out)]


def test_kill_9_of_the_run_then_rerun_gives_the_uninterrupted_dataset(tmp_path):
    rows = [(0, a) for a in np.linspace(-0.9, 0.9, 12)]
    plan = write_plan(tmp_path / "plan.csv", rows)
    out = tmp_path / "killed"
    cmd = _cli(out, plan, tmp_path, 0.03)
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 60
    done_at_kill = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.is_file():
            done_at_kill = journal.read_text().count('"event": "plant"')
            if done_at_kill >= 3 and list((out / ".progress").glob("plant-*")):  # and a plant in flight
                break
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)  # the driver: its workers and fork server must follow
    proc.wait()
    deadline = time.monotonic() + 15
    while _group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _group(proc.pid) == [], "worker processes outlived the killed run"
    assert 3 <= done_at_kill < 12, f"could not interrupt the run mid-way ({done_at_kill} plants done)"
    assert len(RunStore(out).finished()) < 12
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "12/12 plants" in again.stdout
    resumed = load_dataset(out)
    _check_rows(resumed, list(range(12)))
    assert len(resumed) == 12 * 4
    # The journal keeps both sessions, the killed one too, and the plants it left in flight.
    info = dataset_info(out)
    assert info["sessions"] == 2 and info["interrupted_plants"] >= 1
    info_text = subprocess.run([sys.executable, "-m", "calib", "dataset", "info", str(out)], capture_output=True,
                               text=True, timeout=60).stdout
    assert "over 2 session(s)" in info_text and "interrupted by a stopped session" in info_text
    ref = tmp_path / "uninterrupted"
    run_sweep(_faulty(tmp_path, 0.03), ref, plan="table", plan_file=plan,
              settings=SweepSettings(optimizer="random", budget=10, keep=4), workers=1)
    pd.testing.assert_frame_equal(resumed, load_dataset(ref))


@pytest.mark.timeout(120)
def test_dask_cluster_survives_a_killed_worker_and_matches_the_local_pool(tmp_path):
    rows = [(0, 0.1), (3, 0.2), (1, 0.3), (0, 0.4), (0, -0.2)]
    plan = write_plan(tmp_path / "plan.csv", rows)
    (tmp_path / "m_local").mkdir()
    (tmp_path / "m_dask").mkdir()
    # Locally the kill-once plant finds its marker and runs normally (local crashes are tested above).
    (tmp_path / "m_local" / "killed-0.200000").write_text("")
    local = run_sweep(_faulty(tmp_path / "m_local"), tmp_path / "local", plan="table", plan_file=plan,
                      settings=SETTINGS, workers=2)
    seen = []
    dask = run_sweep(_faulty(tmp_path / "m_dask"), tmp_path / "dask", plan="table", plan_file=plan,
                     settings=SETTINGS, dask_workers=2, progress=lambda s: seen.append((s.done, s.failed)))
    # The mode 3 plant killed its worker once (markers prove it) and were rerun on a new one.
    assert [p.name for p in (tmp_path / "m_dask").iterdir()] == ["killed-0.200000"]
    assert (local.done, local.failed) == (dask.done, dask.failed) == (5, 1)
    assert "died" in dask.failed_plants[2] and "KilledWorker" in dask.failed_plants[2]
    assert seen[0] == (0, 0) and seen[-1] == (5, 1)
    a, b = load_dataset(tmp_path / "local"), load_dataset(tmp_path / "dask")
    _check_rows(b, [0, 1, 2, 3, 4])
    pd.testing.assert_frame_equal(a.drop(columns="reason"), b.drop(columns="reason"))
    journal = RunStore(tmp_path / "dask").finished()
    assert journal[2]["status"] == "failed" and journal[1]["status"] == "ok"


def test_unwritable_run_directory_fails_before_work_starts(tmp_path):
    from typer.testing import CliRunner

    from calib_cli.main import app

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = CliRunner().invoke(app, ["dataset", "--problem", "rosenbrock", "-n", "2", "-k", "5", "-o", str(blocker / "run")])
    assert result.exit_code == 2
    assert "is not writable" in result.output and "Traceback" not in result.output


def _limit_file_size():
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (12_000, 12_000))


def test_disk_full_leaves_no_corrupt_part_and_a_rerun_completes(tmp_path):
    plan = write_plan(tmp_path / "plan.csv", [(0, 0.1), (0, 0.2)])
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "calib", "dataset", "--problem", "faulty_family:make", "--plan", "table",
           "--plan-file", str(plan), "--optimizer", "random", "--budget", "400", "-k", "400", "--workers", "1",
           "-o", str(out)]
    full = subprocess.run(cmd, capture_output=True, text=True, timeout=120, preexec_fn=_limit_file_size)
    assert full.returncode == 2, full.stderr
    assert "cannot write the part of plant" in full.stderr and "File too large" in full.stderr
    assert len(full.stderr.strip().splitlines()) == 1
    assert list((out / "parts").iterdir()) == []  # neither a part nor a temporary file
    assert RunStore(out).finished() == {}
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    data = load_dataset(out)
    _check_rows(data, [0, 1])
    assert len(data) == 800


@pytest.mark.timeout(60)
def test_existing_dask_scheduler_address(tmp_path):
    from distributed import LocalCluster

    plan = write_plan(tmp_path / "plan.csv", [(0, 0.1), (0, 0.2), (0, 0.3)])
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        summary = run_sweep(_faulty(tmp_path), tmp_path / "run", plan="table", plan_file=plan, settings=SETTINGS,
                            scheduler=cluster.scheduler_address)
    assert (summary.done, summary.failed) == (3, 0)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["executor"]["scheduler"].startswith("tcp://")
    _check_rows(load_dataset(tmp_path / "run"), [0, 1, 2])
    from calib.dataset.executors import DaskExecutor
    from calib.errors import ConfigError

    with pytest.raises(ConfigError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        list(DaskExecutor(scheduler="tcp://127.0.0.1:9", connect_timeout=0.5).run([object()]))


def test_progress_reports_experiments_of_plants_in_flight(tmp_path):
    plan = write_plan(tmp_path / "plan.csv", [(0, 0.1)])
    states = []
    run_sweep(_faulty(tmp_path, delay=0.06), tmp_path / "run", plan="table", plan_file=plan,
              settings=SweepSettings(optimizer="random", budget=40, keep=5), workers=1,
              progress=lambda s: states.append((s.done, s.running, s.completed, s.rate)))
    during = [s for s in states if s[0] == 0 and s[1] > 0]
    assert during, states
    assert all(0 < running < 40 and 0 < completed < 1 and rate > 0 for _, running, completed, rate in during)
    assert states[-1][:3] == (1, 0, 1.0)
    assert list((tmp_path / "run" / ".progress").iterdir()) == []


def test_a_sweep_that_cannot_fit_on_the_disk_is_refused_before_work_starts(tmp_path):
    from calib.errors import DataError

    huge = SweepSettings(optimizer="random", budget=10, keep=10**9)  # parts of 10^9 rows each
    with pytest.raises(DataError, match=r"not enough free space in .*MB needed for the remaining plants"):
        run_sweep({"name": "rosenbrock", "options": {"n": 2}}, tmp_path / "run", n=3, settings=huge, workers=1)
    assert RunStore(tmp_path / "run").entries() == []


def test_retry_failed_reruns_only_the_failed_plants_once_the_cause_is_fixed(tmp_path):
    from typer.testing import CliRunner

    from calib_cli.main import app

    plan = write_plan(tmp_path / "plan.csv", [(0, 0.1), (8, 0.2), (0, -0.3)])
    (tmp_path / "broken").write_text("")
    out = tmp_path / "run"
    args = ["dataset", "--problem", "faulty_family:make", "--problem-option", f"marker_dir={tmp_path}", "-p", "isolate=false",
            "--plan", "table", "--plan-file", str(plan), "--optimizer", "random", "--budget", "12", "-k", "5",
            "--workers", "1", "-o", str(out)]
    runner = CliRunner()
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    assert dataset_info(out)["failed_plants"] == 1
    before = load_dataset(out)
    (tmp_path / "broken").unlink()
    # A plain rerun resumes: the failed plant stays recorded as failed.
    assert runner.invoke(app, args).exit_code == 0
    assert dataset_info(out)["failed_plants"] == 1
    retried = runner.invoke(app, args + ["--retry-failed"])
    assert retried.exit_code == 0, retried.output
    assert "(2 from earlier runs)" in retried.output
    info, after = dataset_info(out), load_dataset(out)
    assert info["failed_plants"] == 0 and info["done"] == 3
    _check_rows(after, [0, 1, 2])
    assert after[after["instance"] == 1]["ok"].all() and len(after[after["instance"] == 1]) == 5
    # The plants that had succeeded are untouched.
    pd.testing.assert_frame_equal(after[after["instance"] != 1].reset_index(drop=True),
                                  before[before["instance"] != 1].reset_index(drop=True),
                                  check_dtype=False)  # info columns were float beside the failure row's NaN


def test_transfer_pass_records_failed_experiments_and_retries_a_raising_plant(tmp_path):
    from calib.dataset.transfer import transfer_optima
    from calib.errors import DataError

    # Plant 2 fails experiments with x2 > 0.3 (data); plant 3 kills its worker while `broken` exists.
    plan = write_plan(tmp_path / "plan.csv", [(0, 0.9), (0, -0.9), (5, 0.0), (8, 0.1)])
    out = tmp_path / "run"
    run_sweep(_faulty(tmp_path), out, plan="table", plan_file=plan, settings=SETTINGS, workers=2)
    best = load_dataset(out).query("rank == 0").set_index("instance")
    (tmp_path / "broken").write_text("")
    with pytest.raises(DataError, match=r"failed for plant\(s\) 3 \(worker process died"):
        transfer_optima(out, workers=2)
    done = RunStore(out).finished_pass("transfer")
    assert sorted(done) == [0, 1, 2]
    two = pd.read_parquet(out / "parts" / "transfer-000002.parquet").set_index("info.from_plant")
    high = best.loc[two.index, "x.x2"] > 0.3
    assert high.any() and not high.all()
    assert (~two.loc[high[high].index, "ok"]).all() and two.loc[high[~high].index, "ok"].all()
    assert (two.loc[~two["ok"], "reason"] == "SimulationError: plant fell over").all()
    (tmp_path / "broken").unlink()
    again = transfer_optima(out, workers=2)
    assert (again.plants, again.resumed, again.evaluations) == (4, 3, 3)
    _check_rows(load_dataset(out), [0, 1, 2, 3])
