"""calib.start: a model chooses how Meta-GLIS starts, on selection plants, and keeps the choice."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from calib.calibrate import model_settings
from calib.start import CANDIDATES, START_FILE, StartChoice, checkpoints, decide, run_selection_plant, start_line


def _model(root, name: str, de_budget: int, start_plants: int = 6):
    """Rosenbrock n = 3, 12 training plants optimised by DE with ``de_budget`` experiments each."""
    from calib.dataset import SweepSettings, run_sweep
    from calib.pipeline import train

    run_sweep({"name": "rosenbrock", "options": {"n": 3}}, root / name / "dataset", n=12, seed=0, workers=1,
              settings=SweepSettings(optimizer="de", budget=de_budget, keep=40))
    train(root / name / "dataset", root / name / "model", kind="pca", settings={"latent_dim": 2},
          calibration={"budget": 20}, start_plants=start_plants, workers=1)
    return root / name / "model"


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("start")
    # 1500 DE experiments reach the optimum of a 3-D Rosenbrock; 100 stop far from it, where the
    # PCA's points (a least-squares plane through the noisy optima) are better than any of them.
    return {"converged": _model(root, "converged", 1500), "short": _model(root, "short", 100)}


def test_decide_counts_checkpoints_and_keeps_the_stored_start_on_a_tie():
    a = np.array([[1.0, 0.5], [2.0, 2.0]])
    b = np.array([[0.9, 0.6], [2.0, 1.0]])
    assert decide(dict(zip(CANDIDATES, (a, b)))) == ("latent", {"stored+local": 1, "latent": 2})
    assert decide(dict(zip(CANDIDATES, (a, a)))) == ("stored+local", {"stored+local": 0, "latent": 0})
    assert checkpoints(20) == (5, 10, 20) and checkpoints(7) == (5, 7) and checkpoints(3) == (3,)


@pytest.mark.parametrize("which, expected", [("converged", "stored+local"), ("short", "latent")])
def test_the_model_starts_where_its_selection_plants_were_better(models, which, expected):
    model = models[which]
    assert model_settings(model).stages == expected
    choice = StartChoice.from_dict(json.loads((model / START_FILE).read_text()))
    assert choice.stages == expected and choice.planned == 6 and choice.checkpoints == (5, 10, 20)
    # The first plants settled it: the rest could not have changed the choice (checked below).
    assert choice.plants < 6 and "could not change the choice" in choice.summary()
    # The stored evidence is what decides: recounting it gives the choice and the win counts.
    assert decide({c: np.array(choice.best[c]) for c in CANDIDATES}) == (expected, choice.wins)
    assert choice.wins[expected] > choice.wins[next(c for c in CANDIDATES if c != expected)]
    assert start_line(model).startswith(f"Meta-GLIS starts with {expected!r}: lower than")


def test_settled_means_the_plants_left_cannot_change_the_choice():
    from calib.start import settled

    def best(first_wins, second_wins):
        a = np.r_[np.zeros(first_wins), np.ones(second_wins)]
        return {CANDIDATES[0]: a, CANDIDATES[1]: 1 - a}

    assert settled(best(9, 0), 9)  # even 9 more for the other is a tie, which keeps the first
    assert not settled(best(0, 9), 9) and settled(best(0, 10), 9)
    assert not settled(best(3, 2), 2) and settled(best(3, 2), 1) and settled(best(2, 2), 0)


@pytest.mark.parametrize("which", ["converged", "short"])
def test_stopping_early_chooses_what_all_selection_plants_choose(models, which):
    from calib.problems import cached_family
    from calib.start import SELECTION_SEED

    model = models[which]
    choice = StartChoice.from_dict(json.loads((model / START_FILE).read_text()))
    manifest = json.loads((model / "manifest.json").read_text())
    spec = {"name": "rosenbrock", "options": {"n": 3}}
    thetas = cached_family(spec).sample_theta(6, SELECTION_SEED)
    settings = {**json.loads((model / "metaglis.json").read_text()), "stages": "auto"}
    rest = [run_selection_plant({"plant": i, "theta": thetas[i].tolist(), "seed": SELECTION_SEED, "spec": spec,
                                 "settings": settings, "model_dir": str(model),
                                 "dataset_dir": manifest["inputs"]["dataset_dir"], "checkpoints": [5, 10, 20]})
            for i in range(choice.plants, 6)]
    full = {c: np.array(choice.best[c] + [r[c] for r in rest]) for c in CANDIDATES}
    assert decide(full)[0] == choice.stages


def test_the_evidence_is_the_candidates_real_values(models):
    from calib.calibrate import MetaGLISSettings
    from calib.problems import cached_family
    from calib.start import SELECTION_SEED

    model = models["short"]
    manifest = json.loads((model / "manifest.json").read_text())
    dataset = manifest["inputs"]["dataset_dir"]
    spec = {"name": "rosenbrock", "options": {"n": 3}}
    theta = cached_family(spec).sample_theta(6, SELECTION_SEED)[2]
    settings = {**json.loads((model / "metaglis.json").read_text()), "stages": "auto"}
    again = run_selection_plant({"plant": 2, "theta": theta.tolist(), "seed": SELECTION_SEED, "spec": spec,
                                 "settings": settings, "model_dir": str(model), "dataset_dir": dataset,
                                 "checkpoints": [5, 10, 20]})
    choice = json.loads((model / START_FILE).read_text())
    for c in CANDIDATES:
        np.testing.assert_array_equal(again[c], choice["best"][c][2])
    assert MetaGLISSettings(**settings).budget == 20


def test_calibrate_runs_the_chosen_start(models):
    from calib.pipeline import calibrate_plant
    from calib.stored import load_stored

    from calib.problems import cached_family

    model = models["converged"]
    theta = cached_family({"name": "rosenbrock", "options": {"n": 3}}).sample_theta(1, 99)[0]
    cal = calibrate_plant(model, theta)
    assert cal.settings.stages == "stored+local"
    frame = cal.result.history
    stage = frame["stage"].to_numpy()
    assert stage[0] == 1 and set(stage) <= {1, 3}
    manifest = json.loads((model / "manifest.json").read_text())
    stored = load_stored(manifest["inputs"]["dataset_dir"], {"name": "rosenbrock", "options": {"n": 3}})
    first = frame[frame["stage"] == 1][["x.x1", "x.x2", "x.x3"]].to_numpy()
    np.testing.assert_array_equal(first, stored.ordered_for(np.array(theta))[: len(first)])


def test_a_model_without_a_choice_runs_the_latent_search_and_can_choose_later(tmp_path):
    from calib.pipeline import choose_model_start

    model = _model(tmp_path, "later", 1500, start_plants=0)
    assert model_settings(model).stages == "auto" and not (model / START_FILE).exists()
    assert start_line(model).endswith("(no start chosen: the latent search)")
    counted = []
    choice = choose_model_start(model, plants=3, workers=1, progress=lambda d, t: counted.append((d, t)))
    assert model_settings(model).stages == choice.stages == "stored+local"
    # Progress counts experiments: 3 plants x 2 starts x 20 planned, ending at those it needed.
    assert counted[0] == (0, 120) and counted[-1] == (40 * choice.plants, 40 * choice.plants)


def test_validation_runs_the_models_own_stage_settings(models, tmp_path):
    """A validation of a model runs (and its bound covers) every Meta-GLIS setting of the model,
    not only those ValidationSettings names: here stage 1's length and patience."""
    from calib.calibrate import covered, save_model_settings
    import shutil
    from dataclasses import replace

    from calib.validate import ValidationSettings, validate

    model = tmp_path / "model"
    shutil.copytree(models["converged"], model)
    save_model_settings(model, replace(model_settings(model), n_stored=3, stored_patience=None))
    s = ValidationSettings(plants=2, seed=1000, budget=12, reference="de", reference_budget=300,
                           methods=("meta-glis",), require_bound=False)
    validate(model, tmp_path / "v", s, workers=1)
    h = pd.read_parquet(tmp_path / "v" / "history.parquet")
    mg = h[h["method"] == "meta-glis"]
    assert mg.groupby("plant")["stage"].apply(lambda st: int((st == 1).sum())).eq(3).all()
    manifest = json.loads((tmp_path / "v" / "manifest.json").read_text())
    assert manifest["covers"] == {**covered(model_settings(model)), "budget": 12}
    assert manifest["covers"]["n_stored"] == 3 and "stored_patience" not in manifest["covers"]


def test_the_report_shows_the_start_and_its_evidence(models, tmp_path):
    from calib.report import render_report

    root = models["converged"].parent
    render_report(root, tmp_path / "report.html")
    import html as markup

    html = markup.unescape((tmp_path / "report.html").read_text())
    choice = StartChoice.from_dict(json.loads((models["converged"] / START_FILE).read_text()))
    assert "How Meta-GLIS starts" in html and choice.summary() in html
    a, b = (np.asarray(choice.best[c]) for c in CANDIDATES)
    for j, budget in enumerate(choice.checkpoints):  # one row per budget with the win counts of that budget
        assert f"<td>{budget}</td><td>{int((a[:, j] < b[:, j]).sum())}</td><td>{int((b[:, j] < a[:, j]).sum())}</td>" \
            in html.replace("\n", "").replace(" ", "")


def test_an_interrupted_selection_resumes_from_its_finished_plants(tmp_path):
    import shutil

    from calib.pipeline import choose_model_start
    from calib.start import START_PARTS

    model = _model(tmp_path, "resume", 1500, start_plants=0)
    fresh = tmp_path / "fresh"
    shutil.copytree(model, fresh)
    expected = choose_model_start(fresh, plants=3, workers=1)

    def interrupt(done, total):
        if done:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        choose_model_start(model, plants=3, workers=1, progress=interrupt)
    parts = sorted((model / START_PARTS).glob("plant-*.json"))
    assert [p.name for p in parts] == ["plant-0.json"]
    assert model_settings(model).stages == "auto" and not (model / START_FILE).exists()

    # The finished plant is taken from its part, not run again: progress starts at its 40
    # experiments, and the choice matches the uninterrupted one.
    counted = []
    again = choose_model_start(model, plants=3, workers=1, progress=lambda d, t: counted.append((d, t)))
    assert counted[0] == (40, 120) and counted[-1] == (40 * again.plants, 40 * again.plants)
    assert again.to_dict() == expected.to_dict()
    assert not (model / START_PARTS).exists()  # start.json holds the evidence now


def test_train_run_again_after_an_interruption_resumes_its_selection(tmp_path):
    from calib.dataset import SweepSettings, run_sweep
    from calib.pipeline import train
    from calib.start import START_PARTS

    run_sweep({"name": "rosenbrock", "options": {"n": 3}}, tmp_path / "dataset", n=12, seed=0, workers=1,
              settings=SweepSettings(optimizer="de", budget=300, keep=40))

    def fit(progress):
        return train(tmp_path / "dataset", tmp_path / "model", kind="pca", settings={"latent_dim": 2},
                     calibration={"budget": 20}, start_plants=3, workers=1, start_progress=progress)

    def interrupt(done, total):
        if done:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fit(interrupt)
    assert len(list((tmp_path / "model" / START_PARTS).glob("plant-*.json"))) == 1
    counted = []
    fit(lambda d, t: counted.append((d, t)))  # the same seeded fit: its finished plant is kept
    assert counted[0] == (40, 120) and counted[-1][0] == counted[-1][1] >= 40
    assert (tmp_path / "model" / START_FILE).is_file() and not (tmp_path / "model" / START_PARTS).exists()


def test_a_part_is_reused_only_by_the_fit_it_was_run_for(tmp_path):
    import shutil

    from calib.pipeline import choose_model_start
    from calib.start import START_PARTS

    def interrupt(done, total):
        if done:
            raise KeyboardInterrupt

    model = _model(tmp_path, "stale", 1500, start_plants=0)
    with pytest.raises(KeyboardInterrupt):
        choose_model_start(model, plants=2, workers=1, progress=interrupt)
    other = tmp_path / "other"
    shutil.copytree(model, other)
    part = json.loads((model / START_PARTS / "plant-0.json").read_text())
    ran = part["best"]
    # Values no real run gives, under the part's own key, are taken as they are ...
    part["best"] = {c: [-1e9] * len(v) for c, v in ran.items()}
    (model / START_PARTS / "plant-0.json").write_text(json.dumps(part))
    assert choose_model_start(model, plants=2, workers=1).best[CANDIDATES[0]][0] == [-1e9] * len(ran[CANDIDATES[0]])
    # ... and under another fit's digest the plant runs again.
    part["task"]["fit"] = "0" * 64
    (other / START_PARTS / "plant-0.json").write_text(json.dumps(part))
    assert choose_model_start(other, plants=2, workers=1).best[CANDIDATES[0]][0] == ran[CANDIDATES[0]]


def test_the_same_seeded_autoencoder_fit_has_the_same_digest(tmp_path):
    """The fit's duration is in model.json; the digest that keys the selection parts leaves it out."""
    from calib.dataset import SweepSettings, run_sweep
    from calib.embed.fit import train_model
    from calib.calibrate import fit_digest

    run_sweep({"name": "rosenbrock", "options": {"n": 3}}, tmp_path / "ds", n=12, seed=0, workers=1,
              settings=SweepSettings(optimizer="de", budget=300, keep=40))
    for name, seed in (("a", 1), ("b", 1), ("c", 2)):
        train_model(tmp_path / "ds", tmp_path / name, kind="autoencoder", settings={"latent_dim": 2, "epochs": 50, "seed": seed})
    seconds = [json.loads((tmp_path / n / "model.json").read_text())["fit"]["seconds"] for n in "ab"]
    assert seconds[0] != seconds[1]
    assert fit_digest(tmp_path / "a") == fit_digest(tmp_path / "b") != fit_digest(tmp_path / "c")


def test_the_evidence_does_not_depend_on_the_order_plants_finished_in(tmp_path):
    """Plants that finished beyond the settling point (a faster worker) are not evidence: the
    same first plants are, however many finished."""
    import shutil

    from calib.manifest import write_json
    from calib.pipeline import choose_model_start
    from calib.calibrate import fit_digest
    from calib.start import START_PARTS, SELECTION_SEED, _part_key

    model = _model(tmp_path, "order", 1500, start_plants=0)
    other = tmp_path / "other"
    shutil.copytree(model, other)
    first = choose_model_start(model, plants=6, workers=1)
    assert first.plants < 6
    # As if every plant had finished before the driver looked: all six in the parts.
    manifest = json.loads((other / "manifest.json").read_text())
    spec = {"name": "rosenbrock", "options": {"n": 3}}
    from calib.problems import cached_family

    thetas = cached_family(spec).sample_theta(6, SELECTION_SEED)
    settings = {**json.loads((other / "metaglis.json").read_text()), "stages": "auto"}
    for i in range(6):
        task = {"plant": i, "theta": thetas[i].tolist(), "seed": SELECTION_SEED, "spec": spec, "settings": settings,
                "model_dir": str(other), "dataset_dir": manifest["inputs"]["dataset_dir"], "checkpoints": [5, 10, 20]}
        write_json(other / START_PARTS / f"plant-{i}.json",
                   {"task": _part_key(task, fit_digest(other)), "best": run_selection_plant(task)})
    counted = []
    again = choose_model_start(other, plants=6, workers=1, progress=lambda d, t: counted.append((d, t)))
    assert counted == [(240, 240), (240, 240)]  # every plant came from its part; none ran
    assert again.to_dict() == first.to_dict()


def test_a_selection_plant_interrupted_mid_run_replays_its_logged_experiments(tmp_path):
    """A Ctrl-C inside the first selection plant: its experiments so far are logged and the
    rerun replays them (a cart-pole selection plant runs for minutes)."""
    import shutil

    from calib.pipeline import choose_model_start
    from calib.problems.rosenbrock import RosenbrockFamily
    from calib.start import START_PARTS

    model = _model(tmp_path, "mid", 1500, start_plants=0)
    fresh = tmp_path / "fresh"
    shutil.copytree(model, fresh)
    expected = choose_model_start(fresh, plants=2, workers=1)
    calls = []
    real = RosenbrockFamily.evaluate

    def counted(self, x, theta, seed=0):
        if len(calls) == 27:  # the first candidate's 20 and 7 of the second's
            raise KeyboardInterrupt
        calls.append(1)
        return real(self, x, theta, seed)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(RosenbrockFamily, "evaluate", counted)
        with pytest.raises(KeyboardInterrupt):
            choose_model_start(model, plants=2, workers=1)
        logs = {p.stem.rsplit("-", 1)[1]: len(p.read_text().splitlines()) - 1
                for p in (model / START_PARTS / ".inflight").glob("plant-0-*.jsonl")}
        assert logs == {CANDIDATES[0]: 20, CANDIDATES[1]: 7}
        calls.clear()
        again = choose_model_start(model, plants=2, workers=1)
    assert len(calls) == 2 * 20 * again.plants - 27  # the 27 logged experiments are not run again
    assert again.to_dict() == expected.to_dict()
