import numpy as np
import pytest

from calib.calibrate import MetaGLIS, MetaGLISSettings, calibrate, latent_design
from calib.embed import load_embedding
from calib.errors import ConfigError
from calib.problems.rosenbrock import RosenbrockFamily
from calib.stored import StoredOptima, load_stored


@pytest.fixture(scope="module")
def setup(rosen_run):
    fam = RosenbrockFamily(3)
    theta = fam.sample_theta(1, seed=99)[0]
    return fam, theta, load_embedding(rosen_run["pca"])


def test_meta_glis_searches_the_latent_box(setup):
    fam, theta, emb = setup
    s = MetaGLISSettings(budget=15, n_initial=4, initial="lhs", stages="latent", delta=0.1, rbf_epsilon=1.0, seed=3)
    res = calibrate(fam, theta, emb, s)
    h = res.history
    Z = h[["z.0", "z.1"]].to_numpy()
    assert len(h) == 15 and np.all((Z >= 0) & (Z <= 1))
    # Every evaluated x is the decoded z, and f is the family's value there.
    X = h[[f"x.{n}" for n in fam.x_space.names]].to_numpy()
    np.testing.assert_allclose(X, emb.decode(Z), atol=1e-12)
    np.testing.assert_allclose(h["f"], fam.values(X, theta))
    assert res.best_f == h["f"].min()
    np.testing.assert_array_equal(h["best_so_far"], np.minimum.accumulate(h["f"]))


def test_calibration_is_reproducible_and_seeded(setup):
    fam, theta, emb = setup
    s = MetaGLISSettings(budget=10, n_initial=4, initial="lhs", stages="latent", seed=5)
    a = calibrate(fam, theta, emb, s).history
    b = calibrate(fam, theta, emb, s).history
    c = calibrate(fam, theta, emb, MetaGLISSettings(budget=10, n_initial=4, initial="lhs", stages="latent", seed=6)).history
    np.testing.assert_array_equal(a["f"], b["f"])
    assert not np.array_equal(a["f"], c["f"])


def test_ask_tell_requires_matching_ask(setup):
    _, _, emb = setup
    opt = MetaGLIS(emb, MetaGLISSettings(budget=5, n_initial=2, initial="lhs", stages="latent"))
    with pytest.raises(ConfigError, match="without a matching ask"):
        opt.tell(np.zeros(3), 1.0)


def test_theta_outside_training_box_warns_in_the_library(setup):
    import warnings

    fam, _, emb = setup
    th = fam.theta_space.upper * 1.1
    with pytest.warns(UserWarning, match="theta lies outside the box: A=") as caught:
        calibrate(fam, th, emb, MetaGLISSettings(budget=3, n_initial=2, initial="lhs", stages="latent"))
    assert "B=" in str(caught[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # inside the box: no warning
        calibrate(fam, (fam.theta_space.lower + fam.theta_space.upper) / 2, emb,
                  MetaGLISSettings(budget=3, n_initial=2, initial="lhs", stages="latent"))


def test_settings_validated():
    with pytest.raises(ConfigError, match="n_initial"):
        MetaGLISSettings(budget=5, n_initial=6)
    with pytest.raises(ConfigError, match="initial must be one of"):
        MetaGLISSettings(initial="random")


@pytest.fixture(scope="module")
def stored(rosen_run):
    return load_stored(rosen_run["dataset"], RosenbrockFamily(3).spec)


def test_data_design_starts_at_distinct_encoded_training_optima(setup, stored):
    fam, theta, emb = setup
    res = calibrate(fam, theta, emb, MetaGLISSettings(budget=8, n_initial=4, initial="data", seed=1, stages="latent"), stored=stored)
    Z0 = res.history[["z.0", "z.1"]].to_numpy()[:4]
    encoded = np.clip(emb.encode(stored.best_x[0]), 0, 1)
    # Each initial point is the encoding of some training plant's best point, all different.
    d = np.linalg.norm(Z0[:, None, :] - encoded[None, :, :], axis=2)
    assert np.all(d.min(axis=1) < 1e-12)
    assert len(np.unique(d.argmin(axis=1))) == 4
    # and no two initial points coincide (each is the medoid of a different k-means cluster).
    assert np.min(np.linalg.norm(Z0[:, None] - Z0[None], axis=2)[np.triu_indices(4, 1)]) > 0


def test_nearest_design_follows_theta(setup, stored):
    fam, _, emb = setup
    encoded = np.clip(emb.encode(stored.best_x[0]), 0, 1)
    for plant in (0, 5):
        theta = stored.thetas[plant]
        Z0 = latent_design(emb, stored, 3, "nearest", seed=0, theta=theta)
        np.testing.assert_allclose(Z0[0], encoded[plant], atol=1e-12)
        order = stored.plant_order(theta)
        np.testing.assert_allclose(Z0, encoded[order[:3]], atol=1e-12)


def test_data_designs_need_the_dataset(setup):
    fam, theta, emb = setup
    empty = StoredOptima.empty(fam.theta_space.dim, fam.x_space.dim)
    with pytest.raises(ConfigError, match="needs the training meta-dataset"):
        calibrate(fam, theta, emb, MetaGLISSettings(budget=5, n_initial=2), stored=empty)
    with pytest.raises(ConfigError, match="needs the training meta-dataset"):
        calibrate(fam, theta, emb, MetaGLISSettings(budget=5, n_initial=2))


def test_a_budget_below_the_models_n_initial_takes_n_initial_down():
    from calib.calibrate import changed_settings

    base = MetaGLISSettings(budget=30, n_initial=10)
    assert changed_settings(base, {"budget": 4}).n_initial == 4
    assert changed_settings(base, {"budget": 20}).n_initial == 10
    with pytest.raises(ConfigError, match=r"n_initial must lie in \[1, budget=4\], got 5"):
        changed_settings(base, {"budget": 4, "n_initial": 5})  # asked for: not changed behind the user's back
    with pytest.raises(ConfigError, match="budget"):
        changed_settings(base, {"budget": 0})


def test_without_a_covering_validation_the_nearest_one_says_what_differs(tmp_path):
    import json
    from dataclasses import replace

    from calib.calibrate import VALIDATIONS, covered, guarantee_lines

    mine = MetaGLISSettings(budget=30, initial="data")
    near = covered(replace(mine, budget=20))
    far = covered(replace(mine, budget=50, initial="nearest", delta=0.1))
    # The far one is the latest: the line must still name only what the near one changes.
    (tmp_path / VALIDATIONS).write_text("".join(json.dumps({"covers": c}) + "\n" for c in (near, far)))
    line, = guarantee_lines(tmp_path, mine)
    assert line.endswith("(the nearest was validated with budget=20)"), line
    # A covering validation that compared methods without Meta-GLIS has no bound: said, not silent.
    (tmp_path / VALIDATIONS).write_text(json.dumps({"covers": covered(mine), "bounds": {}, "m": 5,
                                                    "validation": "runs/cmp"}) + "\n")
    line, = guarantee_lines(tmp_path, mine)
    assert line.startswith("no guarantee: the validations covering these settings (runs/cmp) compared methods "
                           "without Meta-GLIS's bound (calib validate MODEL_DIR -m 185"), line


def test_a_later_small_validation_does_not_hide_the_guarantee_of_a_larger_one(tmp_path):
    import json

    from calib.calibrate import VALIDATIONS, covered, guarantee_lines

    mine = MetaGLISSettings(budget=30)
    name = "meta-glis vs glis"

    def entry(where, m, bound):
        return {"covers": covered(mine), "bounds": {name: bound}, "m": m, "alpha": 0.1, "delta": 0.05,
                "validation": where}

    big, small = entry("runs/val-200", 200, 0.0123), entry("runs/val-8", 8, None)
    (tmp_path / VALIDATIONS).write_text(json.dumps(big) + "\n" + json.dumps(small) + "\n")
    line, = guarantee_lines(tmp_path, mine)
    assert line.startswith("guarantee (runs/val-200): with confidence 95%") and "Psi <= 0.0123 of glis" in line
    (tmp_path / VALIDATIONS).write_text(json.dumps(small) + "\n")
    line, = guarantee_lines(tmp_path, mine)
    assert line.startswith(f"{name}: validated on 8 plants in runs/val-8, too few for a bound") and "m >= " in line


def test_a_theta_vector_of_the_wrong_length_names_the_familys_theta():
    from calib.calibrate import theta_from_options

    fam = RosenbrockFamily(3)
    with pytest.raises(ConfigError, match=rf"the theta vector has 3 values; the family's theta has {fam.theta_space.dim} "
                                          rf"\({', '.join(fam.theta_space.names)}\)"):
        theta_from_options(fam, None, [1.0, 2.0, 3.0])
