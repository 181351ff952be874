"""Fixtures for report tests: run directories written from real computed numbers, and a real browser.

``write_validation`` lays out a validation run exactly as ``calib validate`` does (manifest,
plants, history, final, bounds) from seeded random searches on real Rosenbrock plants, with the
bounds from :func:`calib.bounds.gap_bound` on the actual gaps; ``write_trajectories`` adds
closed-loop trajectories of a real discretised plant under a PD law; ``write_calibration`` one
calibration run. ``open_report`` loads a page in Debian's headless Chromium through Playwright.

pytest runs with --import-mode=importlib, so tests reach these helpers through the ``runs`` and
``chromium`` fixtures rather than by importing this file.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from calib.bounds import gap_bound, performance_gap
from calib.errors import BoundError
from calib.manifest import write_json, write_manifest
from calib.problems.rosenbrock import RosenbrockFamily

ALPHA, DELTA = 0.2, 0.1
"""Loose levels so that a small m (>= 38) already gives a bound."""


def _search(family: RosenbrockFamily, theta: np.ndarray, rng: np.random.Generator, budget: int,
            centre: np.ndarray | None, width: float) -> np.ndarray:
    lo, hi = family.x_space.lower, family.x_space.upper
    if centre is None:
        return rng.uniform(lo, hi, size=(budget, family.n))
    return np.clip(centre + rng.uniform(-width, width, size=(budget, family.n)), lo, hi)


def write_validation(out: Path, m: int = 40, n: int = 4, seed: int = 7, budget: int = 30, reference_budget: int = 200,
                     failures: int = 3, name_suffix: str = "") -> dict:
    """A validation run of m Rosenbrock plants with methods de (reference), glis and meta-glis."""
    family = RosenbrockFamily(n)
    thetas = family.sample_theta(m, seed)
    rng = np.random.default_rng(seed)
    names = family.x_space.names
    rows = []
    for plant, theta in enumerate(thetas):
        # Stand-ins: the reference searches long, "meta-glis" searches a small box around where
        # the reference ended, "glis" searches the whole box with the latent budget.
        X_ref = _search(family, theta, rng, reference_budget, None, 0)
        best_ref = X_ref[np.argmin(family.values(X_ref, theta))]
        runs = {"de": X_ref, "glis": _search(family, theta, rng, budget, None, 0),
                "meta-glis" + name_suffix: _search(family, theta, rng, budget, best_ref, 0.3)}
        for method, X in runs.items():
            f = family.values(X, theta)
            ok = np.ones(len(f), bool)
            if method == "glis" and plant < failures:
                ok[budget // 2] = False
                f[budget // 2] = family.failure_value
            best = np.minimum.accumulate(np.where(ok, f, np.inf))
            for k in range(len(f)):
                rows.append({"plant": plant, "eval": k, "method": method, **{f"x.{v}": X[k, j] for j, v in enumerate(names)},
                             "f": f[k], "ok": bool(ok[k]), "reason": "" if ok[k] else "simulation crashed at t = 3.2 s",
                             "best_so_far": best[k], "seconds": 1e-4, "method_seconds": 0.01 * len(f)})
    history = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"plants": m, "seed": seed, "alpha": ALPHA, "delta": DELTA, "budget": budget, "glis_budget": budget,
                "reference": "de", "reference_budget": reference_budget, "methods": ["meta-glis", "glis"]}
    write_manifest(out, "validation", settings=settings, seeds={"plants": seed}, problem=family.describe(),
                   inputs={"model_dir": None, "dataset_dir": None}, extra={"reference": "de"})
    plants = pd.DataFrame({"plant": np.arange(m)})
    for j, v in enumerate(family.theta_space.names):
        plants[f"theta.{v}"] = thetas[:, j]
    plants.to_parquet(out / "plants.parquet", index=False)
    history.to_parquet(out / "history.parquet", index=False)
    final = (history.groupby(["plant", "method"], sort=True)
             .agg(best_f=("best_so_far", "last"), evals=("eval", "size"), failures=("ok", lambda v: int((~v).sum())),
                  seconds=("method_seconds", "first")).reset_index())
    final.to_parquet(out / "final.parquet", index=False)
    wide = final.pivot(index="plant", columns="method", values="best_f")
    bounds = {}
    latent = "meta-glis" + name_suffix
    for other in ("de", "glis"):
        psi = performance_gap(wide[latent].to_numpy(), wide[other].to_numpy())
        entry = {"latent": latent, "against": other, "psi": psi.tolist(), "plants": wide.index.tolist()}
        try:
            entry["bound"], entry["error"] = gap_bound(psi, ALPHA, DELTA).to_dict(), None
        except BoundError as exc:
            entry["bound"], entry["error"] = None, str(exc)
        bounds[f"{latent} vs {other}"] = entry
    write_json(out / "bounds.json", bounds)
    return bounds


def write_trajectories(out: Path, plants: int = 12, failed: int = 2, seed: int = 3) -> pd.DataFrame:
    """Closed loops of a cart-like double integrator with friction under a PD law, per plant."""
    rng = np.random.default_rng(seed)
    rows = []
    for plant in range(plants):
        mass, friction = rng.uniform(0.5, 2.5), rng.uniform(0.1, 0.5)
        ts = rng.choice([0.01, 0.02, 0.025])
        kp, kd = (8.0, 3.0) if plant >= failed else (-2.0, 0.1)  # a failed tuning drives the loop unstable
        t = np.arange(0, 10 + 1e-9, ts)
        p_ref = np.interp(t, [0, 2, 4, 8, 10], [0, 0, 0.8, 0.8, 0])
        p = v = psi = 0.0
        ok = True
        for k, tk in enumerate(t):
            u = float(np.clip(kp * (p_ref[k] - p) - kd * v, -10, 10))
            rows.append({"plant": plant, "method": "meta-glis", "t": tk, "p": p, "p_ref": p_ref[k], "psi": psi, "u": u, "ok": ok})
            a = (u - friction * v) / mass
            v += ts * a
            p += ts * v
            psi = 0.3 * np.tanh(a / 10)
            if abs(p) > 1.1:
                ok = False
        if not ok:
            for r in rows:
                if r["plant"] == plant:
                    r["ok"] = False
    frame = pd.DataFrame(rows)
    frame.to_parquet(out / "trajectories.parquet", index=False)
    return frame


def write_calibration(out: Path, budget: int = 25, seed: int = 5) -> pd.DataFrame:
    """One Meta-GLIS-shaped calibration: latent points z decoded by a fixed affine map, real f."""
    family = RosenbrockFamily(4)
    theta = family.sample_theta(1, seed)[0]
    rng = np.random.default_rng(seed)
    Z = rng.uniform(0, 1, size=(budget, 2))
    A = np.array([[2.0, 0.0], [0.0, 2.0], [1.0, 1.0], [1.0, -1.0]])
    X = family.x_space.clip(Z @ A.T - 1.0)
    f = family.values(X, theta)
    ok = np.ones(budget, bool)
    ok[3] = False
    f[3] = family.failure_value
    frame = pd.DataFrame({"eval": np.arange(budget), "method": "meta-glis", "z.0": Z[:, 0], "z.1": Z[:, 1]})
    for j, name in enumerate(family.x_space.names):
        frame[f"x.{name}"] = X[:, j]
    frame["f"], frame["ok"] = f, ok
    frame["reason"] = np.where(ok, "", "objective returned nan")
    frame["best_so_far"] = np.minimum.accumulate(np.where(ok, f, np.inf))
    out.mkdir(parents=True, exist_ok=True)
    frame.to_parquet(out / "history.parquet", index=False)
    best = int(np.argmin(np.where(ok, f, np.inf)))
    write_json(out / "result.json", {"best_x": X[best].tolist(), "best_f": float(f[best]), "best_z": Z[best].tolist(),
                                     "x_names": family.x_space.names})
    write_manifest(out, "calibration", settings={"budget": budget}, seeds={"glis": seed}, problem=family.describe(),
                   inputs={"model_dir": "/nonexistent/model"}, extra={"theta": theta.tolist(), "model_dir": "/nonexistent/model"})
    return frame


CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"

# Figures are div.calib-plot: plotly.js 2.x names its own SVG groups "plot", so a bare .plot
# selector would count those too.
# Marks plotly draws: lines and fills (path with a non-trivial d), markers, bars, heat-map images.
MARKS_JS = """
() => Array.from(document.querySelectorAll('.calib-plot')).map(div => {
  const layer = div.querySelector('.cartesianlayer');
  const paths = layer ? Array.from(layer.querySelectorAll('.trace path')) : [];
  const drawn = paths.filter(p => { const d = p.getAttribute('d') || ''; return d.length > 8 && !/^M0,0Z?$/.test(d); });
  const images = layer ? layer.querySelectorAll('.hm image, image').length : 0;
  return {id: div.id, traces: layer ? layer.querySelectorAll('.trace').length : 0, marks: drawn.length + images,
          svg: div.querySelectorAll('.main-svg').length};
})
"""


def require_chromium() -> None:
    if not Path(CHROMIUM).is_file() and shutil.which("chromium") is None:
        pytest.skip(f"{CHROMIUM} is absent: install Debian's chromium (.ci/browser-setup.sh) to run browser tests")


@dataclass
class PageResult:
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    figures: list[dict] = field(default_factory=list)
    text: str = ""
    svg_text: str = ""
    """Every text element plotly drew, joined by newlines."""
    sentences: list[str] = field(default_factory=list)
    screenshot: Path | None = None


def open_report(html: Path, screenshot_name: str) -> PageResult:
    """Load the page, wait until every figure reports drawn, collect errors, requests and marks."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    result = PageResult()
    url = html.resolve().as_uri()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.on("console", lambda m: result.console_errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: result.page_errors.append(str(e)))
            page.on("request", lambda r: result.requests.append(r.url))
            page.on("dialog", lambda d: (result.page_errors.append(f"dialog opened: {d.message}"), d.dismiss()))
            page.goto(url, wait_until="load", timeout=60_000)
            page.wait_for_function(
                "document.querySelectorAll('.calib-plot').length === document.querySelectorAll('.calib-plot[data-drawn]').length",
                timeout=60_000,
            )
            result.figures = page.evaluate(MARKS_JS)
            result.text = page.inner_text("body")
            result.svg_text = page.evaluate("() => Array.from(document.querySelectorAll('.calib-plot text')).map(t => t.textContent).join('\\n')")
            result.sentences = page.eval_on_selector_all(".claim .sentence", "els => els.map(e => e.textContent)")
            ARTIFACTS.mkdir(exist_ok=True)
            result.screenshot = ARTIFACTS / screenshot_name
            page.screenshot(path=str(result.screenshot), full_page=True)
        finally:
            browser.close()
    return result


def check_page(page, html_path) -> None:
    """What every report page must satisfy in a real browser."""
    assert page.console_errors == [] and page.page_errors == []
    assert set(page.requests) == {html_path.resolve().as_uri()}, "the page fetched something besides itself"
    assert page.figures, "no figures on the page"
    empty = [f for f in page.figures if f["marks"] == 0 or f["svg"] == 0]
    assert not empty, f"figures without drawn marks: {empty}"
    assert page.screenshot is not None and page.screenshot.stat().st_size > 10_000


@pytest.fixture(scope="session")
def runs() -> SimpleNamespace:
    """The run-directory writers and the levels they use."""
    return SimpleNamespace(ALPHA=ALPHA, DELTA=DELTA, write_validation=write_validation,
                           write_trajectories=write_trajectories, write_calibration=write_calibration)


@pytest.fixture(scope="session")
def chromium() -> SimpleNamespace:
    """open_report(html, screenshot_name) and check_page(page, html); skips without /usr/bin/chromium."""
    require_chromium()
    return SimpleNamespace(open_report=open_report, check_page=check_page)


@pytest.fixture(scope="session")
def fixture_root(tmp_path_factory) -> Path:
    """A run holding a validation (with closed-loop trajectories) and a calibration."""
    root = tmp_path_factory.mktemp("runs") / "run"
    write_validation(root / "validation")
    write_trajectories(root / "validation")
    write_calibration(root / "calibration")
    return root


@pytest.fixture(scope="session")
def validation_dir(fixture_root) -> Path:
    return fixture_root / "validation"
