"""The demo's steps: generate → grade (active learning) → train → tune → validate → score."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mpctune.demo.client import ServiceClient
from mpctune.demo.server import LocalService

Progress = Callable[[str, float, str], None]
"""(stage, fraction done, message) → None."""


@dataclass(frozen=True)
class DemoConfig:
    """Budgets of one demo run.

    Attributes
    ----------
    calibrator : str
        Name of the simulated calibrator in :data:`mpctune.expert.CALIBRATORS`.
    n_closed_loop, n_synthetic : int
        Trajectories the generate job makes (closed-loop responses / synthesised ones).
    label_rounds : tuple of int
        Grades given before each training round (active learning uses the newest model).
    ensemble : int
        Cost-model ensemble members.
    initial_points, iterations : int
        Tuning budget per region.
    seed : int
        Seeds every job and the calibrator's noise.
    workers : int
        Local worker processes of the service.
    """

    calibrator: str = "balanced"
    n_closed_loop: int = 120
    n_synthetic: int = 60
    label_rounds: tuple[int, ...] = (60, 60, 60)
    ensemble: int = 5
    initial_points: int = 20
    iterations: int = 30
    seed: int = 0
    workers: int = 2

    @classmethod
    def quick(cls, **overrides: Any) -> DemoConfig:
        """Small budgets for CI: the same steps, minutes on two cores."""
        base = cls(
            n_closed_loop=48,
            n_synthetic=24,
            label_rounds=(36, 36),
            ensemble=3,
            initial_points=6,
            iterations=8,
        )
        return DemoConfig(**{**base.__dict__, **overrides})


@dataclass(frozen=True)
class RegionScore:
    """One region under the calibrator's true cost (badness, lower is better)."""

    region: int
    theta: tuple[float, float]
    default: float
    tuned: float

    @property
    def gain(self) -> float:
        """Improvement of the tuned controller over the default tuning (badness points)."""
        return self.default - self.tuned


@dataclass(frozen=True)
class DemoResult:
    """What the demo measured."""

    wall_s: float
    labels: int
    scores: tuple[RegionScore, ...]
    tracking: dict[str, Any]
    label_curve: tuple[tuple[int, float], ...]
    controller: dict[str, Any]
    responses: dict[int, dict[str, Any]] = field(default_factory=dict)
    cycle: dict[str, Any] | None = None

    @property
    def regions_improved(self) -> int:
        """Regions where the tuned controller beats the default under the true cost."""
        return sum(s.gain > 0.0 for s in self.scores)

    @property
    def mean_score_gain(self) -> float:
        """Mean improvement over regions (badness points of the true cost)."""
        return float(np.mean([s.gain for s in self.scores]))

    def headline(self) -> str:
        """The benchmark's last line."""
        return (
            f"demo wall_s={self.wall_s:.1f} labels={self.labels} "
            f"regions_improved={self.regions_improved}/{len(self.scores)} "
            f"mean_score_gain={self.mean_score_gain:.3f}"
        )


def _users(database_url: str) -> tuple[str, str]:
    from mpctune.store import Role, open_store

    store = open_store(database_url)
    _, engineer = store.users.create("demo-engineer", Role.ENGINEER)
    _, calibrator = store.users.create("demo-calibrator", Role.CALIBRATOR)
    return engineer, calibrator


def _grade_round(
    client: ServiceClient, n: int, calibrator: Any, rng: np.random.Generator, progress: Progress
) -> int:
    """Grade up to ``n`` items the service offers; return how many were graded."""
    from mpctune.features import features_from_mapping

    for i in range(n):
        item = client.get("/labelling/next")
        if item is None:
            return i
        values = dict(zip(item["features"]["names"], item["features"]["values"], strict=True))
        F = features_from_mapping(values, calibrator.feature_set)[None, :]
        grade = float(np.clip(calibrator.grade(F, rng)[0], 0.0, 10.0))
        key = f"demo-{item['trajectory_id']}-{i}-{rng.integers(1 << 30)}"
        client.post(
            "/labels",
            {"trajectory_id": item["trajectory_id"], "grade": grade, "client_key": key},
        )
        progress("grade", (i + 1) / n, f"{i + 1}/{n} grades")
    return n


def _true_scores(controller: dict[str, Any], calibrator: Any) -> tuple[RegionScore, ...]:
    """Default vs tuned step responses of every region, scored by the hidden cost.

    The default is the paper's controller with the default weights (what a calibrator had);
    the tuned set runs the controller it was tuned for (its provenance's option).
    """
    from mpctune.features import response_features
    from mpctune.mpc import OffsetFree, Weights
    from mpctune.plant import default_regions
    from mpctune.sim import step_responses

    regions = default_regions().regions
    entries = sorted(controller["regions"], key=lambda e: e["region"])
    tuned = [Weights(np.array(e["P"]), np.array(e["Q"]), np.array(e["R"])) for e in entries]
    chosen = [regions[e["region"]] for e in entries]
    option = (controller.get("provenance") or {}).get("controller") or {}
    offset_free = (
        OffsetFree.from_dict(option.get("offset_free_option") or {})
        if option.get("offset_free")
        else None
    )
    default = step_responses(chosen, [Weights.default()] * len(chosen))
    after = step_responses(chosen, tuned, offset_free=offset_free)

    def badness(responses: list[Any]) -> np.ndarray:
        F = np.stack([response_features(r, calibrator.feature_set).values for r in responses])
        return np.asarray(calibrator.true_badness(F), dtype=float)

    d, t = badness(default), badness(after)
    return tuple(
        RegionScore(e["region"], (float(e["theta"][0]), float(e["theta"][1])), d[i], t[i])
        for i, e in enumerate(entries)
    )


def _noop(stage: str, fraction: float, message: str) -> None:
    del stage, fraction, message


def run_demo(
    config: DemoConfig, *, workspace: Path | None = None, progress: Progress = _noop
) -> DemoResult:
    """Run the framework end to end through a local service; see the module docstring.

    Parameters
    ----------
    config : DemoConfig
        Budgets.
    workspace : Path or None
        Folder for the service's database and log (a temporary one by default).
    progress : callable
        Receives (stage, fraction, message) as the run goes.
    """
    from mpctune.expert import CALIBRATORS

    calibrator = CALIBRATORS[config.calibrator]
    rng = np.random.default_rng(config.seed)
    start = time.perf_counter()
    tmp = None if workspace is not None else tempfile.TemporaryDirectory(prefix="mpctune-demo-")
    folder = workspace if workspace is not None else Path(tmp.name)  # type: ignore[union-attr]
    try:
        with LocalService(folder, workers=config.workers) as service:
            engineer_token, calibrator_token = _users(service.database_url)
            engineer = ServiceClient(service.base_url, engineer_token)
            grader = ServiceClient(service.base_url, calibrator_token)

            def watch(stage: str) -> Callable[[float, str], None]:
                return lambda f, m: progress(stage, f, m)

            job = engineer.submit(
                "generate",
                {
                    "n_closed_loop": config.n_closed_loop,
                    "n_synthetic": config.n_synthetic,
                    "seed": config.seed,
                },
            )
            engineer.wait(job, on_progress=watch("generate"))
            labels, curve, cost_model_id = 0, [], None
            for n in config.label_rounds:
                labels += _grade_round(grader, n, calibrator, rng, progress)
                job = engineer.submit("train", {"ensemble": config.ensemble, "seed": config.seed})
                result = engineer.wait(job, on_progress=watch("train"))["result"]
                cost_model_id = int(result["cost_model_id"])
                model = engineer.get(f"/cost-models/{cost_model_id}")
                rho = model["metrics"].get("test", {}).get("spearman", float("nan"))
                curve.append((labels, float(rho)))
            job = engineer.submit(
                "tune",
                {
                    "cost_model_id": cost_model_id,
                    "initial_points": config.initial_points,
                    "iterations": config.iterations,
                    "seed": config.seed,
                },
            )
            result = engineer.wait(job, on_progress=watch("tune"))["result"]
            controller_id = int(result["controller_set_id"])
            job = engineer.submit("validate", {"controller_set_id": controller_id})
            engineer.wait(job, on_progress=watch("validate"))
            controller = engineer.get(f"/controllers/{controller_id}")
            responses = {
                e["region"]: engineer.get(
                    f"/controllers/{controller_id}/responses", region=e["region"]
                )
                for e in controller["regions"]
            }
            cycle = engineer.get(f"/controllers/{controller_id}/cycle")
            engineer.close()
            grader.close()
    finally:
        if tmp is not None:
            tmp.cleanup()
    progress("score", 0.0, "scoring under the calibrator's true cost")
    scores = _true_scores(controller, calibrator)
    return DemoResult(
        wall_s=time.perf_counter() - start,
        labels=labels,
        scores=scores,
        tracking=dict(cycle.get("tracking", {})) if cycle else {},
        label_curve=tuple(curve),
        controller=controller,
        responses=responses,
        cycle=cycle,
    )
