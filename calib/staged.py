"""The staged Meta-GLIS: stored optima, then the latent space, then a local search in x.

Each stage fixes what the one before cannot do:

1. **stored** -- the exact best points of training plants (never their decodings: the decoder
   moves every point a little, and on a family whose optima cluster tightly that is most of the
   error). Nearest plants in theta first, or k-means representatives of all plants (setting
   ``stored_points``). Their encodings, with the values the exact points got, are the initial
   design of the latent GLIS.
2. **latent** -- GLIS over the latent box [0, 1]^n_z through the decoder (calib.calibrate's
   MetaGLIS): the search that generalises between training plants.
3. **local** -- first the rank-weighted mean of the best points found (``recombine``; the
   stored optima of nearby plants scatter around the new plant's optimum, and their mean is
   often nearer it than any of them), then CMA-ES in x started at the best point, with a small
   step: the decoder's image is a manifold, so no latent search gets below the best value on it
   (the latent floor); a search in x does. With at most two hyperparameters GLIS in x, told
   every experiment so far, replaces CMA-ES there (``local_method``, :data:`LOCAL_GLIS_MAX_DIM`).

The rule that moves between stages (:class:`StageRule`, documented and measured by
``bench/staged_ablation.py``): stage 1 takes at most ``n_stored`` stored points; in
``stored+local``, after ``stored_patience`` of them in a row without a gain, stage 3 starts and
the rest of the list comes in between, after 1, 2, 4, ... local steps (the wait doubling with
each stored point that brings no gain, back to 1 after one that does); but when no experiment of
stage 1 completed (``transfer_check``: each failed or stopped early, so the stored neighbourhood
holds no controller for this plant), the latent search runs next, as in 'stored+latent+local'
with stage 1 done. With stage 2, the start
alternates the ``n_stored`` stored points with the ``n_initial`` points of the latent initial design (``interleave``; a poor meta-dataset or a poor
decoder then costs half the start, not all of it); then stage 2 runs until ``patience``
latent experiments in a row improved the best value by less than ``min_gain`` of the spread
between the median and the best value seen, or until it has used ``latent_share`` of the
experiments left after the stored points; stage 3 then runs, and hands back to stage 2 after
``local_patience`` local experiments in a row without a gain while stage 2 has budget left.
Without a later stage, stage 1 runs the whole stored list (``stages='stored'`` is the
stored-optima baseline).

Measured (bench/staged_ablation.py, 30 held-out plants, budgets 5-100): no fixed choice of
stages wins on every family. Where the training optima are converged (Rosenbrock, DE with
100,000 experiments) stored+local is never worse than the stored optima; where they are not
(20,000 experiments) the latent search alone is best and the local stage useless; on the curved
family stored+local and the latent search trade places. All three, alternating, is
within a few tenths of a percent of the best alternative on converged Rosenbrock, but worse
than the latent search alone on the short-trained one. So the default ('auto') lets each model
choose between 'stored+local' and 'latent' on selection plants (calib.start).
"""

from __future__ import annotations

import warnings
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib.errors import ConfigError
from calib.optim.base import AskTellOptimizer, Outcome
from calib.stored import StoredOptima

STAGE_NAMES = ("stored", "latent", "local")
"""The stages, in the order they run; ``MetaGLISSettings.stages`` names a subset joined by '+'."""


AUTO = "auto"
"""``stages`` of a model that chooses its own start (calib.start); without a choice, 'latent'."""


def resolve_stages(stages: str) -> str:
    """The stages a setting runs: 'auto' not yet chosen is the latent search alone."""
    return "latent" if str(stages).strip() == AUTO else str(stages)


def parse_stages(stages: str) -> tuple[str, ...]:
    """('stored', 'latent', ...) from 'stored+latent+...' or 'auto'; order and spelling checked."""
    stages = resolve_stages(stages)
    names = tuple(s.strip() for s in str(stages).split("+") if s.strip())
    unknown = [s for s in names if s not in STAGE_NAMES]
    if unknown or not names:
        raise ConfigError(f"stages must be 'auto' or a '+'-joined subset of {'+'.join(STAGE_NAMES)}, got {stages!r}")
    if list(names) != sorted(set(names), key=STAGE_NAMES.index):
        raise ConfigError(f"stages run in the order {'+'.join(STAGE_NAMES)}, each once; got {stages!r}")
    return names


@dataclass(frozen=True)
class StageRule:
    """When the staged Meta-GLIS moves from one stage to the next (see the module docstring)."""

    n_stored: int
    """Stage-1 experiments (exact stored optima)."""
    patience: int
    """Stage 2 ends after this many latent experiments in a row without a gain."""
    min_gain: float
    """A gain: the best value fell by more than this fraction of (median - best) of the values seen."""
    latent_share: float
    """Stage 2 ends at the latest after this fraction of the experiments left after stage 1."""

    def latent_cap(self, budget: int) -> int:
        """Most stage-2 experiments in a run of ``budget`` (at least one while any are left)."""
        left = max(0, budget - self.n_stored)
        return min(left, max(1, int(np.ceil(self.latent_share * left)))) if left else 0

    def latent_done(self, stalled: int, used: int, budget: int) -> bool:
        """Whether stage 2 is over after ``used`` latent experiments, the last ``stalled`` without a gain."""
        return stalled >= self.patience or used >= self.latent_cap(budget)

    @staticmethod
    def gained(best_before: float, value: float, values: np.ndarray, min_gain: float) -> bool:
        """Whether ``value`` improved ``best_before`` by more than ``min_gain`` of the spread."""
        if not np.isfinite(value):
            return False
        if not np.isfinite(best_before):
            return True
        finite = values[np.isfinite(values)]
        spread = float(np.median(finite) - best_before) if len(finite) else 0.0
        return value < best_before - min_gain * max(spread, 0.0)


def latent_design(embedding: Any, stored: StoredOptima, n: int, how: str, seed: int,
                  theta: np.ndarray | None = None) -> np.ndarray | None:
    """The initial latent points of Meta-GLIS (None for the Latin hypercube).

    Stage 1 of the staged Meta-GLIS replaces this design by the exact stored points (their
    encodings); it remains the design of the latent search alone (``stages='latent'``).

    The training optima are where the decoder is accurate and where good controllers were
    found, so they make a better start than a design spread over the whole latent box, most of
    which decodes to points no training plant liked. 'data' needs no theta: k-means over the
    encoded best point of every training plant, each cluster represented by its medoid (a real
    encoded optimum), the largest cluster first. 'nearest' takes the n training plants nearest
    to ``theta``. Points are distinct; GLIS fills any shortfall from its Latin hypercube.
    """
    if how == "lhs":
        return None
    if stored.plants == 0:
        raise ConfigError(f"initial design {how!r} needs the training meta-dataset (the model names none; pass it)")
    if how == "nearest" and (theta is None or stored.theta_space is None):
        raise ConfigError("initial design 'nearest' needs the plant's theta and the training plants' thetas")
    Z = np.clip(np.asarray(embedding.encode(stored.best_x[0]), dtype=float), 0.0, 1.0)
    if how == "nearest":
        Z = Z[stored.plant_order(theta)]
    else:
        Z = _medoids(Z, n, seed)
    _, first = np.unique(np.round(Z, 12), axis=0, return_index=True)
    return Z[np.sort(first)][:n]


def _medoids(Z: np.ndarray, k: int, seed: int) -> np.ndarray:
    return Z[_medoid_rows(Z, k, seed)]


def _medoid_rows(Z: np.ndarray, k: int, seed: int) -> np.ndarray:
    """Rows of ``Z`` that are the medoids of a k-means clustering, the largest cluster first."""
    from scipy.cluster.vq import kmeans2

    if len(Z) <= k:
        return np.arange(len(Z))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty cluster only means fewer representatives
        centres, labels = kmeans2(Z, k, seed=np.random.default_rng(seed), minit="++")
    sizes = np.bincount(labels, minlength=k)
    out = []
    for j in np.argsort(-sizes, kind="stable"):
        rows = np.flatnonzero(labels == j)
        if len(rows):
            out.append(rows[np.argmin(((Z[rows] - centres[j]) ** 2).sum(axis=1))])
    return np.asarray(out, dtype=int)


def stored_points(embedding: Any, stored: StoredOptima, n: int | None, how: str, seed: int,
                  theta: np.ndarray | None) -> np.ndarray:
    """The exact stored optima stage 1 evaluates, in order (``n`` None: every distinct one).

    'nearest': the best point of each training plant, nearest in normalised theta first, then the
    plants' lower-ranked points. 'data' (no theta needed): the k-means representatives of
    :func:`calib.calibrate.latent_design` first (the exact points, not their decodings), then the
    rest in stored order.
    """
    if stored.plants == 0:
        raise ConfigError("the staged Meta-GLIS starts from the training optima: it needs the training "
                          "meta-dataset (the model names none; pass it)")
    if how == "nearest":
        if theta is None or stored.theta_space is None:
            raise ConfigError("stored_points 'nearest' needs the plant's theta and the training plants' thetas")
        points = stored.ordered_for(theta)
    elif how == "data":
        best = stored.best_x[0]
        Z = np.clip(np.asarray(embedding.encode(best), dtype=float), 0.0, 1.0)
        first = best[_medoid_rows(Z, len(best) if n is None else n, seed)]
        rest = stored.ordered_for(None)
        points = np.vstack([first, rest])
        _, keep = np.unique(points, axis=0, return_index=True)
        points = points[np.sort(keep)]
    else:
        raise ConfigError(f"stored_points must be 'nearest' or 'data', got {how!r}")
    return points if n is None else points[:n]


def stage_one_points(embedding: Any, stored: StoredOptima, settings: Any, theta: np.ndarray | None) -> np.ndarray:
    """The exact stored optima stage 1 of ``settings`` evaluates, in order: at most ``n_stored``
    when a later stage follows, else every distinct one (``stages='stored'``)."""
    later = len(parse_stages(settings.stages)) > 1
    return stored_points(embedding, stored, settings.n_stored if later else None, settings.stored_points,
                         settings.seed, theta)


def _alternate(a: int, b: int) -> list[int]:
    """[1, 2, 1, 2, ...]: a ones and b twos, alternating while both last."""
    out = []
    for i in range(max(a, b)):
        out += ([1] if i < a else []) + ([2] if i < b else [])
    return out


LOCAL_GLIS_MAX_DIM = 2
"""Most hyperparameters for which ``local_method='auto'`` refines with GLIS in x, not CMA-ES.

In two dimensions GLIS in x has nearly converged after 20 experiments, where CMA-ES with a
small step may still be walking towards an optimum far from the stored ones. On a 2-gain PI
loop (models/PIMotor, 12 benchmark plants) stage 3 by CMA-ES left Meta-GLIS worse than GLIS in
x at 20 experiments (mean best 0.2633 against 0.2613); by GLIS it is at 0.2616, undecided (a PI
loop as a user's factory, bench/pi_factory.py: worse, 0.0093 against 0.0090, then undecided). It
is a trade, not a free gain: GLIS wins big on the plants whose optimum is far from the stored
ones and ends a little above CMA-ES on most others. Where that is all there is (Rosenbrock n = 2,
converged stored optima: +0.014 on 119.5, 21 of 24 plants; the smooth curved family n = 2 with
stages forced to 'stored+local': +0.002 on 1.0, 19 of 24) both stay undecided against the
stored optima or the model chose the latent search anyway. At n = 3 GLIS is worse than CMA-ES on
Rosenbrock (18 of 24 plants) and so is not used there (README, "Few hyperparameters")."""


def local_method(method: str, dim: int) -> str:
    """Stage 3's search in x: ``method``, with 'auto' resolved by the number of hyperparameters."""
    if method == "auto":
        return "glis" if dim <= LOCAL_GLIS_MAX_DIM else "cmaes"
    return method


LOCAL_STEP_FLOOR = 1e-4
"""Smallest initial step of stage 3, a fraction of each variable's range."""


def local_step(X: np.ndarray, best: np.ndarray, lower: np.ndarray, upper: np.ndarray, scale: float,
               largest: float) -> float:
    """Initial CMA-ES step of stage 3: ``scale`` times the RMS distance per variable (box units)
    from ``best`` to the nearest other point of ``X``, within [1e-4, ``largest``].

    The right step differs 30-fold between families: the stored optima of nearby Rosenbrock
    plants lie about 0.004 apart (a step of 0.001 improves on the best, 0.003 never does in 100
    experiments), those of the curved family about 0.1 (0.03 is best). The distance between the
    good points found is the local length scale both show."""
    U = (np.asarray(X, dtype=float) - lower) / (upper - lower)
    b = (np.asarray(best, dtype=float) - lower) / (upper - lower)
    d = np.sqrt(np.mean((U - b) ** 2, axis=1))
    d = d[d > 0]
    if not len(d):
        return float(largest)
    return float(np.clip(scale * d.min(), LOCAL_STEP_FLOOR, largest))


def recombination(X: np.ndarray) -> np.ndarray:
    """The weighted mean of the rows of ``X``, best first, with CMA-ES's recombination weights
    w_i proportional to log(mu + 1/2) - log(i)."""
    X = np.asarray(X, dtype=float)
    w = np.log(len(X) + 0.5) - np.log(np.arange(1, len(X) + 1))
    return (w / w.sum()) @ X


class StagedMetaGLIS(AskTellOptimizer):
    """Ask/tell Meta-GLIS in three stages (module docstring); each history row has its ``stage``
    (1, 2 or 3) and, for stages 1 and 2, the latent point ``z.*`` GLIS was told."""

    name = "meta-glis"

    def __init__(self, embedding: Any, settings: Any, stored: StoredOptima | None, theta: np.ndarray | None = None,
                 *, points: np.ndarray | None = None, design: np.ndarray | None = None, **glis_options: Any):
        """``settings``: a :class:`calib.calibrate.MetaGLISSettings` (its ``budget`` sets the
        stage-2 cap); ``stored``: the training optima (stage 1); ``theta``: the plant, for the
        nearest stored optima. With ``stored`` None, ``points`` and ``design`` are the stage-1
        list (:func:`stage_one_points`) and the latent design (:func:`latent_design`, None: the
        Latin hypercube) computed before: an external session fixes both when it starts."""
        space = embedding.x_space
        super().__init__(space.lower, space.upper, seed=settings.seed)
        self.embedding = embedding
        self.settings = settings
        self.stages = parse_stages(settings.stages)
        self.budget = int(settings.budget)
        nz = int(embedding.latent_dim)
        later = len(self.stages) > 1
        if "stored" in self.stages:
            if stored is None and points is None:
                raise ConfigError("the staged Meta-GLIS needs the training optima or its stage-1 points")
            self._stored_x = (stage_one_points(embedding, stored, settings, theta) if stored is not None
                              else np.asarray(points, dtype=float).reshape(-1, self.dim))
            if not later:
                self.capacity = len(self._stored_x)
        else:
            self._stored_x = np.zeros((0, self.dim))
        self._fallback_inputs = (stored, theta, design, glis_options)
        self.fell_back: int | None = None
        """The experiment after which the transfer check sent the search to the latent space (None: it did not)."""
        self.rule = StageRule(n_stored=len(self._stored_x), patience=settings.patience,
                              min_gain=settings.min_gain, latent_share=settings.latent_share)
        self._glis = None
        if "latent" in self.stages:
            # GLIS's initial design: the encodings of the stored points (told their exact values),
            # then the latent design of ``initial``, decoded as before. The stored optima of the
            # nearest plants encode to a tight cluster; the design spreads the start over the
            # training optima (on the curved family the search lost 12 points of median Psi at 30
            # experiments without it).
            zs, design = self._latent_start(self._stored_x, stored, theta, design)
            # Stored points and design points alternate, so that neither a poor meta-dataset
            # (unconverged training optima) nor a poor decoder costs the whole start.
            kinds = _alternate(len(zs), len(design)) if settings.interleave else [1] * len(zs) + [2] * len(design)
            order_s, order_d = iter(range(len(zs))), iter(range(len(design)))
            z0 = [zs[next(order_s)] if k == 1 else design[next(order_d)] for k in kinds]
            self._glis = self._new_glis(np.asarray(z0) if z0 else None, len(zs), glis_options)
            self._start = kinds
        else:
            self._start = [1] * len(self._stored_x)
        self._local = None
        self._local_glis = local_method(settings.local_method, self.dim) == "glis"
        self._recombination_tried = False
        self._stage = self._start[0] if self._start else 2 if "latent" in self.stages else 3
        self._latent_used = 0
        self._stalled = 0
        self._local_stalled = 0
        self._stored_stalled = 0
        self._spread = False
        self._since_stored = 0
        self._backoff = 1
        self._next_stored = 0
        self._pending: deque[tuple[int, np.ndarray | None]] = deque()
        self.switches: dict[int, int] = {}
        """Stage -> index of the first experiment of that stage (for the report and the tests)."""

    # --- the rule ---------------------------------------------------------------------------
    @property
    def stage(self) -> int:
        """The stage the next ask() will come from."""
        return self._stage

    def _advance(self) -> None:
        n = len(self.history) + len(self._pending)
        sp = self.settings.stored_patience
        if sp is not None and self._glis is None and "local" in self.stages and not self._spread \
                and self._stored_stalled >= sp and 1 in self._start[n:]:
            if self._transfer_failed():
                self._fall_back(n)
                return
            # The stored list stopped paying: the local search starts (see _after_stop).
            self._start, self._spread, self._since_stored, self._backoff = self._start[:n], True, 0, 1
        if self._spread and n >= len(self._start):
            self._stage = self._after_stop()
            return
        if n < len(self._start):  # the start: stored points (1) and latent design points (2)
            self._stage = self._start[n]
            return
        if self._stage == 1:
            if len(self.stages) == 1:
                raise ConfigError(f"the staged Meta-GLIS has only {len(self._stored_x)} stored points to propose")
            if not self._spread and self._transfer_failed():
                self._fall_back(n)
                return
            self._stage = 2 if "latent" in self.stages else 3
        if self._stage == 2 and "local" in self.stages and self.rule.latent_done(
                self._stalled, self._latent_used, self.budget):
            self._stage, self._local_stalled = 3, 0
        elif self._stage == 3 and "latent" in self.stages and self._local_stalled >= self.settings.local_patience \
                and self._latent_used < self.rule.latent_cap(self.budget):
            # The local search stalled too: back to the latent search, which may find another basin.
            self._stage, self._stalled = 2, 0

    def _latent_start(self, X: np.ndarray, stored: StoredOptima | None, theta: np.ndarray | None,
                      design: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The encodings of the stored points ``X`` and the latent design (computed from ``stored``,
        else the one given, else none) without the points those encodings already hold."""
        s, nz = self.settings, int(self.embedding.latent_dim)
        zs = np.clip(np.asarray(self.embedding.encode(X), dtype=float), 0.0, 1.0).reshape(-1, nz)
        if stored is not None:
            design = latent_design(self.embedding, stored, s.n_initial, s.initial, s.seed, theta)
        design = np.zeros((0, nz)) if design is None else np.asarray(design, dtype=float).reshape(-1, nz)
        if len(design) and len(zs):
            design = design[np.min(np.linalg.norm(design[:, None, :] - zs[None, :, :], axis=2), axis=1) > 1e-9]
        return zs, design

    def _new_glis(self, x0: np.ndarray | None, n_stored: int, glis_options: dict[str, Any]) -> AskTellOptimizer:
        """GLIS over the latent box from ``x0``, its initial design the ``n_stored`` encodings and ``n_initial`` more."""
        from calib.optim import make_optimizer

        s, nz = self.settings, int(self.embedding.latent_dim)
        return make_optimizer("glis", np.zeros(nz), np.ones(nz), seed=s.seed, x0=x0, n_initial=n_stored + s.n_initial,
                              delta=s.delta, eps=s.rbf_epsilon, transform=s.transform, log_offset=s.log_offset,
                              **glis_options)

    def _transfer_failed(self) -> bool:
        """Whether no experiment of stage 1 (stored+local) completed: each failed or stopped early
        (a closed loop's lost cart or compute-time overrun, its ``stop_reason``). The stored
        neighbourhood then holds no controller for this plant to refine. On the medium cart-pole's
        held-out plant 16 (a long, heavy pole) all 13 stored points stopped early (best J 8.85),
        and CMA-ES around the best of them never found one that kept the pole up in 17 more
        experiments, where the latent search alone did within 8 (calib's and the paper's)."""
        if not self.settings.transfer_check or self._glis is not None \
                or self.stages != ("stored", "local") or not len(self.history):
            return False
        extra = self.history.extra
        return not any(ok and not extra.get(i, {}).get("info.stop_reason") for i, ok in enumerate(self.history.ok))

    def _fall_back(self, n: int) -> None:
        """The latent search after a stage 1 whose points did not transfer: GLIS over the latent box
        from the latent design, told the encodings of the stored points tried with the values
        they got here; then stage 3 and the hand-backs of 'stored+latent+local'."""
        stored, theta, design, glis_options = self._fallback_inputs
        zs, design = self._latent_start(self._stored_x[:self._next_stored], stored, theta, design)
        self._glis = self._new_glis(np.vstack([zs, design]), len(zs), glis_options)
        self._glis.set_failure_value(self.history.failure_value)
        self._tell_design(self._glis, len(zs))  # as stage 1 would have told them with a latent stage
        self.stages = ("stored", "latent", "local")
        self._start = self._start[:n]
        self.rule = replace(self.rule, n_stored=n)
        self._stage, self._stalled, self._latent_used = 2, 0, 0
        self.fell_back = n

    def _tell_design(self, opt: AskTellOptimizer, n: int) -> None:
        """Tell ``opt`` the values of the first ``n`` experiments, asking its initial design in
        order: their points (or their encodings), so the asks are those experiments."""
        raw, ok = self.history.raw, self.history.ok
        for i in range(n):
            opt.tell(np.asarray(opt.ask(), dtype=float), Outcome(float(raw[i]), bool(ok[i]), "" if ok[i] else "failed"))

    def _after_stop(self) -> int:
        """After stage 1 stopped early: local steps, with the next stored point after 1, 2, 4, ...
        of them, the wait doubling with each stored point that brings no gain and back to 1 after
        one that does. On a plant far from the nearest training plants a later stored point can
        still be far better than the neighbourhood of the best so far (Rosenbrock, m = 1000: the
        plants where the stored list kept improving); where the list never improves (the curved
        family) it costs a few experiments."""
        if self._next_stored < len(self._stored_x) and self._since_stored >= self._backoff:
            return 1
        return 3

    def _recombined(self) -> np.ndarray | None:
        """The rank-weighted mean of the best ``recombine`` successful points (None: fewer than two,
        or a point already tried)."""
        mu = int(self.settings.recombine)
        ok = self.history.ok
        if mu < 2 or ok.sum() < 2:
            return None
        X = self.history.X[ok][np.argsort(self.history.raw[ok], kind="stable")[:mu]]
        x = recombination(X)
        return None if (self.history.X == x).all(axis=1).any() else x

    def _start_local(self) -> None:
        from calib.optim import make_optimizer

        s = self.settings
        if self._local_glis:
            # Told every experiment so far, failures included, so its surrogate starts where the
            # stages before left off; it accepts points it did not ask (the stored points that
            # come in between local steps are told to it too).
            X = self.history.X
            design = {"x0": X, "n_initial": len(X)} if len(X) else {}
            self._local = make_optimizer("glis", self.lower, self.upper, seed=self.rng, **design)
            self._local.set_failure_value(self.history.failure_value)
            self._tell_design(self._local, len(X))
            return
        ok = self.history.ok
        start, step = None, s.local_step
        if ok.any():
            X = self.history.X[ok]
            best = X[int(np.argmin(self.history.raw[ok]))]
            start = best
            step = local_step(X, best, self.lower, self.upper, s.local_scale, s.local_step)
        self.local_sigma0 = step
        self._local = make_optimizer("cmaes", self.lower, self.upper, seed=self.rng, x0=start,
                                     sigma0=step, popsize=s.local_popsize)
        self._local.set_failure_value(self.history.failure_value)

    # --- ask/tell ---------------------------------------------------------------------------
    def set_failure_value(self, value: float) -> None:
        super().set_failure_value(value)
        if self._glis is not None:
            self._glis.set_failure_value(value)

    @property
    def pending_z(self) -> np.ndarray | None:
        """The latent point GLIS holds for the last asked x that is not told yet (None in stage 3
        and without a latent stage); an external session records it when it asks."""
        z = self._pending[-1][1] if self._pending else None
        return None if z is None else z.copy()

    @property
    def pending_stage(self) -> int | None:
        """The stage of the last asked x that is not told yet (an external session records it)."""
        return self._pending[-1][0] if self._pending else None

    def ask(self) -> np.ndarray:
        self._advance()
        stage = self._stage
        self.switches.setdefault(stage, len(self.history) + len(self._pending))
        if stage == 1:
            self._since_stored = 0
            i, self._next_stored = self._next_stored, self._next_stored + 1
            z = np.asarray(self._glis.ask(), dtype=float) if self._glis is not None else None
            self._pending.append((1, z))
            return self._stored_x[i].copy()
        if stage == 2:
            z = np.asarray(self._glis.ask(), dtype=float)
            self._pending.append((2, z))
            return np.clip(np.asarray(self.embedding.decode(z[None, :]), dtype=float)[0], self.lower, self.upper)
        self._since_stored += 1
        self._pending.append((3, None))
        if self._local is None and not self._recombination_tried:
            # One experiment before CMA-ES: the best points found are noisy estimates of the
            # plant's optimum around it, and their weighted mean, CMA-ES's own recombination,
            # is often closer than any of them (Rosenbrock: see MetaGLISSettings.recombine).
            self._recombination_tried = True
            x = self._recombined()
            if x is not None:
                return x
        if self._local is None:
            self._start_local()
        return np.asarray(self._local.ask(), dtype=float)

    def tell(self, x: Any, value: Any) -> None:
        if not self._pending:
            raise ConfigError("tell() called without a matching ask()")
        stage, z = self._pending.popleft()
        ok = self.history.ok
        best_before = float(np.min(np.where(ok, self.history.raw, np.inf))) if len(ok) else np.inf
        columns: dict[str, Any] = {"stage": stage}
        if z is not None:
            columns.update({f"z.{i}": float(v) for i, v in enumerate(z)})
        raw, good, _ = self.history.add(x, value, columns=columns)
        if z is not None and (stage == 2 or self.settings.tell_stored):
            self._glis.tell(z, value)
        if stage == 3 and self._local is not None:  # None: the recombined point, told before CMA-ES starts
            self._local.tell(x, value)
        elif self._local_glis and self._local is not None:  # it learns from the stored and latent points in between too
            self._local.tell(x, value)
        gained = good and StageRule.gained(best_before, raw, np.where(ok, self.history.raw[:-1], np.nan),
                                           self.rule.min_gain)
        if stage == 2 and len(self.history) > len(self._start):
            self._latent_used += 1
            self._stalled = 0 if gained else self._stalled + 1
        if stage == 3:
            self._local_stalled = 0 if gained else self._local_stalled + 1
        if stage == 1 and len(ok):
            if self._spread:
                self._backoff = 1 if gained else 2 * self._backoff
            else:
                self._stored_stalled = 0 if gained else self._stored_stalled + 1
