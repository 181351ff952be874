"""The staged Meta-GLIS's transfer check on an FMU calib did not build: the stop reasons it reads
come from a TOML family's closed loop over the hand-written oscillator, not from a test objective.

The stored list holds aggressive controllers (large peaks of s = x + v); the family's output limit
on s stops every one of them, as a new plant unlike the neighbours whose optima were stored would.
The latent line runs from those points to a gentle controller that completes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.calibrate import MetaGLISSettings
from calib.embed.pca import PCAEmbedding, PCASettings
from calib.optim.base import run
from calib.problems.toml_family import family_from_toml
from calib.staged import StagedMetaGLIS
from calib.stored import StoredOptima

pytestmark = pytest.mark.slow  # about 30 closed-loop experiments on the oscillator FMU

THETA = np.array([2.0])


def _family(families, tmp_path, fmu, s_limit=None):
    edits = [("T_exp = 1.0", f"T_exp = 1.0\ny_limits = [1e9, {s_limit}]")] if s_limit else []
    return family_from_toml(families.write(tmp_path, fmu, edits=tuple(edits)), isolated=False, **families.TIMING,
                            timeout=60)


def _points(fam):
    # Random controllers of the box; at k = 2 rows 5, 6, 7, 11 peak at |s| 0.42-0.71, row 0 at 0.26.
    rng = np.random.default_rng(0)
    X = fam.x_space.lower + rng.random((12, fam.x_space.dim)) * (fam.x_space.upper - fam.x_space.lower)
    return X[[5, 6, 7, 11]], X[0]


def _line(fam, aggressive, gentle) -> PCAEmbedding:
    """z = 0 the aggressive points' mean, z = 1 the gentle point (box coordinates)."""
    ua, ug = fam.x_space.to_unit(aggressive).mean(axis=0), fam.x_space.to_unit(gentle)
    length = float(np.linalg.norm(ug - ua))
    emb = PCAEmbedding(PCASettings(latent_dim=1))
    emb.x_space_, emb.mean_, emb.components_ = fam.x_space, ua, ((ug - ua) / length)[:, None]
    emb.score_min_, emb.score_max_ = np.array([0.0]), np.array([length])
    return emb


def _stop_reasons(res) -> list[str]:
    return [res.extra[i]["info.stop_reason"] for i in range(len(res.F))]


def test_stored_points_that_hit_a_foreign_fmus_output_limit_hand_over_to_the_latent_search(families, foreign_fmus,
                                                                                         tmp_path):
    limited = _family(families, tmp_path, foreign_fmus["Oscillator2"], s_limit=0.35)
    aggressive, gentle = _points(limited)
    emb = _line(limited, aggressive, gentle)
    stored = StoredOptima(np.array([[3.0], [4.0], [5.0], [6.0]]), aggressive[None], limited.theta_space)
    s = MetaGLISSettings(stages="stored+local", budget=12, n_initial=3, n_stored=4, seed=2, transfer_check=True)

    opt = StagedMetaGLIS(emb, s, stored, THETA)
    res = run(opt, lambda x: limited.evaluate(x, THETA, seed=1), s.budget)
    stages = [res.extra[i]["stage"] for i in range(len(res.F))]
    # Every stored point lost the limit in the FMU's closed loop: the latent search came next.
    assert _stop_reasons(res)[:4] == ["output_limit"] * 4 and opt.fell_back == 4
    assert stages[:5] == [1, 1, 1, 1, 2] and stages[-1] == 3
    np.testing.assert_allclose(opt._glis.history.X[:4], np.clip(emb.encode(res.X[:4]), 0, 1))
    # It found controllers that complete, and the best point is one of them.
    done = [i for i, why in enumerate(_stop_reasons(res)) if why == ""]
    assert any(stages[i] == 2 for i in done) and int(np.argmin(res.F)) in done
    assert res.F[done].max() < res.F[:4].min()

    # Without the limit the stored points complete: no hand-over, the run of the check turned off.
    free = _family(families, tmp_path, foreign_fmus["Oscillator2"])
    short = replace(s, budget=7)
    kept = StagedMetaGLIS(emb, short, stored, THETA)
    same = run(kept, lambda x: free.evaluate(x, THETA, seed=1), short.budget)
    off = run(StagedMetaGLIS(emb, replace(short, transfer_check=False), stored, THETA),
              lambda x: free.evaluate(x, THETA, seed=1), short.budget)
    assert "" in _stop_reasons(same)[:4] and kept.fell_back is None
    assert 2 not in [same.extra[i]["stage"] for i in range(len(same.F))]
    np.testing.assert_array_equal(same.X, off.X)
