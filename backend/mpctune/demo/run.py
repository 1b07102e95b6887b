"""The demo's steps: generate → grade a cold start (active learning) → a feedback campaign
(rounds of train → tune → propose → the calibrator answers) → validate → score."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mpctune.demo.campaign import grade_next, run_campaign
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
    cold_start : int
        Grades given before the campaign (what its first round trains on).
    campaign_rounds : int
        Feedback rounds of the campaign (a final train and tune follow them).
    campaign_budget : int
        Answers (grades + comparisons) the campaign asks for over its rounds.
    ensemble : int
        Cost-model ensemble members.
    initial_points, iterations : int
        Tuning budget per region of every round.
    seed : int
        Seeds every job and the calibrator's noise.
    workers : int
        Local worker processes of the service.
    """

    calibrator: str = "balanced"
    n_closed_loop: int = 120
    n_synthetic: int = 60
    cold_start: int = 60
    campaign_rounds: int = 3
    campaign_budget: int = 120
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
            cold_start=36,
            campaign_rounds=2,
            campaign_budget=36,
            ensemble=3,
            initial_points=6,
            iterations=8,
        )
        return DemoConfig(**{**base.__dict__, **overrides})

    def campaign_params(self) -> dict[str, Any]:
        """The campaign's parameters (``POST /campaigns``)."""
        return {
            "rounds": self.campaign_rounds,
            "budget": self.campaign_budget,
            "n_initial": self.initial_points,
            "iterations": self.iterations,
            "ensemble": max(2, self.ensemble),
            "round_timeout_s": 600.0,
            "seed": self.seed,
        }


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
class RoundFigure:
    """One campaign round's tuned set under the calibrator's true cost.

    ``round`` 0 is the delivered set (after the last round); ``labels`` and ``rho`` are the
    round's cost model's training labels and held-out Spearman ρ (test split, else dev).
    """

    round: int
    answers: int
    labels: int
    rho: float
    regions_improved: int
    n_regions: int
    mean_gain: float
    mean_confidence: float | None = None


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
    rounds: tuple[RoundFigure, ...] = ()
    feedback_rounds: int = 0
    comparisons: int = 0
    stop_reason: str | None = None

    @property
    def regions_improved(self) -> int:
        """Regions where the tuned controller beats the default under the true cost."""
        return sum(s.gain > 0.0 for s in self.scores)

    @property
    def campaign_answers(self) -> int:
        """Answers the campaign received (its delivered set's figure)."""
        return self.rounds[-1].answers if self.rounds else 0

    @property
    def mean_score_gain(self) -> float:
        """Mean improvement over regions (badness points of the true cost)."""
        return float(np.mean([s.gain for s in self.scores]))

    def headline(self) -> str:
        """The benchmark's last line."""
        return (
            f"demo wall_s={self.wall_s:.1f} labels={self.labels} "
            f"regions_improved={self.regions_improved}/{len(self.scores)} "
            f"mean_score_gain={self.mean_score_gain:.3f} "
            f"campaign_rounds={self.feedback_rounds} answers={self.campaign_answers}"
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
    for i in range(n):
        if not grade_next(client, calibrator, rng):
            return i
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


def _figure(
    round: int, answers: int, model: dict[str, Any], scores: tuple[RegionScore, ...]
) -> RoundFigure:
    # A campaign's rounds train without a test split (every answer trains): their held-out
    # figure is the dev split's, which early stopping saw but no gradient step did.
    metrics = model.get("metrics", {})
    held_out = [metrics.get(s, {}).get("spearman") for s in ("test", "dev")]
    rho = next((r for r in held_out if r is not None), None)
    return RoundFigure(
        round=round,
        answers=answers,
        labels=int(model.get("n_labels", 0)),
        rho=float("nan") if rho is None else float(rho),
        regions_improved=sum(s.gain > 0.0 for s in scores),
        n_regions=len(scores),
        mean_gain=float(np.mean([s.gain for s in scores])) if scores else float("nan"),
    )


def _round_figures(
    engineer: ServiceClient, status: dict[str, Any], calibrator: Any
) -> tuple[RoundFigure, ...]:
    """Every round's tuned set (its tune job's) and the delivered set, under the true cost."""
    out, answers = [], 0
    for r in status["history"]:
        answers += int(r["answered"])
        if r.get("tune_job_id") is None or r.get("cost_model_id") is None:
            continue
        tune = engineer.get(f"/jobs/{r['tune_job_id']}")
        controller = engineer.get(f"/controllers/{tune['result']['controller_set_id']}")
        model = engineer.get(f"/cost-models/{r['cost_model_id']}")
        out.append(_figure(int(r["round"]), answers, model, _true_scores(controller, calibrator)))
    delivered = engineer.get(f"/controllers/{status['controller_set_id']}")
    confidence = [float(x["confidence"]) for x in status["regions"]]
    last = _figure(0, answers, {}, _true_scores(delivered, calibrator))
    out.append(
        replace(
            last,
            labels=out[-1].labels if out else 0,
            rho=out[-1].rho if out else float("nan"),
            mean_confidence=float(np.mean(confidence)) if confidence else None,
        )
    )
    return tuple(out)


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
            labels = _grade_round(grader, config.cold_start, calibrator, rng, progress)
            run = run_campaign(
                engineer, grader, config.campaign_params(), calibrator, rng, progress
            )
            labels += run.grades
            controller_id = int(run.status["controller_set_id"])
            figures = _round_figures(engineer, run.status, calibrator)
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
        label_curve=tuple((f.labels, f.rho) for f in figures if f.round > 0),
        controller=controller,
        responses=responses,
        cycle=cycle,
        rounds=figures,
        feedback_rounds=max(0, len(run.status["history"]) - 1),
        comparisons=run.comparisons,
        stop_reason=run.status.get("stop_reason"),
    )
