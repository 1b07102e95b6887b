"""Label efficiency and training speed of the cost network.

A pool of responses to grade — closed-loop step responses of random tunings over the 12
regions (``mpctune.expert.closed_loop_candidates``) plus synthetic responses built with chosen
features (``mpctune.expert.synthetic_candidates``) — is split into candidates and a held-out
set.  For two simulated calibrators, labels are acquired either at random or actively (a
farthest-point cold start, then batches chosen by ensemble disagreement with
``mpctune.expert.select_queries``); after 25, 50, 100, 200 and 400 graded responses a
5-member cost model is trained on them plus synthesised labels for clearly unacceptable
features (``mpctune.expert.synthesize_labels``) and scored by Spearman's ρ of its predicted
grades against the calibrator's true grades on the held-out responses.  Each curve is the
median over ``SEEDS`` repetitions (different pools, noise and initial weights).

Separately, ``train_s_5000`` is the median CPU time [s] of ``train_cost_model`` on 5 000
labelled samples with the default 5-member ensemble (single torch thread; see ``timing``).

Writes ``bench/out/costmodel.html`` (plotly) and prints a table; the last line is
``costmodel rho_at_100_active=<ρ> rho_at_100_random=<ρ> train_s_5000=<s>``, where each ρ is
the lower of the two calibrators' medians.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from mpctune.costmodel import CostModel, LabelSet, TrainConfig, train_cost_model
from mpctune.expert import (
    CALIBRATORS,
    LabelSynthesis,
    SimulatedCalibrator,
    closed_loop_candidates,
    cold_start,
    select_queries,
    synthesize_labels,
    synthetic_candidates,
)
from mpctune.features import EXTENDED, feature_matrix
from mpctune.plant import default_regions

BUDGETS = (25, 50, 100, 200, 400)
# Batches of actively chosen responses between trainings, up to each budget.
ACTIVE_STEPS = (25, 50, 75, 100, 150, 200, 300, 400)
CALIBRATOR_NAMES = ("balanced", "egr_focused")
SEEDS = (0, 1, 2)
N_CLOSED_LOOP = 1000
N_SYNTHETIC = 500
HELD_OUT_FRACTION = 0.3
N_TIMING = 5000
TIMING_REPEATS = 3
OUT = Path(__file__).resolve().parent / "out" / "costmodel.html"

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Pool:
    """Candidate features (n, l) and held-out features (m, l) of one repetition."""

    candidates: Array
    held_out: Array


def build_pool(rng: np.random.Generator) -> Pool:
    """Closed-loop and synthetic responses, shuffled and split into candidates / held out."""
    responses = closed_loop_candidates(default_regions().regions, N_CLOSED_LOOP, rng)
    closed = feature_matrix(responses, EXTENDED)
    synthetic = np.vstack([s.features.values for s in synthetic_candidates(N_SYNTHETIC, rng)])
    F = np.vstack([closed, synthetic])
    F = F[rng.permutation(F.shape[0])]
    n_held = int(HELD_OUT_FRACTION * F.shape[0])
    return Pool(candidates=F[n_held:], held_out=F[:n_held])


def fit(
    F: Array, calibrator: SimulatedCalibrator, grades: Array, rng: np.random.Generator, seed: int
) -> CostModel:
    """A cost model on graded rows plus synthesised labels for unacceptable features."""
    labels = LabelSet(
        F,
        grades,
        raters=calibrator.name,
        trajectory_ids=np.arange(F.shape[0]),
        feature_set=EXTENDED,
    )
    # Label synthesis extrapolates from what was rated acceptable; before anything rated
    # reaches the acceptance grade it would grade "worse" features above the rated ones.
    synthesis = LabelSynthesis(enabled=bool(np.any(grades >= LabelSynthesis().accept_grade)))
    synth = synthesize_labels(F, rng, grades=grades, config=synthesis)
    if len(synth):
        labels = labels.concat(
            LabelSet(
                synth.features,
                synth.grades,
                raters="synthesis",
                kinds="synthetic",
                weights=synth.weights,
                feature_set=EXTENDED,
            )
        )
    return train_cost_model(labels, config=TrainConfig(), seed=seed)


def held_out_rho(model: CostModel, calibrator: SimulatedCalibrator, pool: Pool) -> float:
    """Spearman's ρ of predicted vs true grades on the held-out responses."""
    predicted = model.predict_grade(pool.held_out)
    return float(stats.spearmanr(predicted, calibrator.true_grade(pool.held_out))[0])


def random_curve(
    pool: Pool, calibrator: SimulatedCalibrator, grades: Array, seed: int
) -> list[float]:
    """Held-out ρ after each budget of responses drawn at random."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(pool.candidates.shape[0])
    out = []
    for n in BUDGETS:
        idx = order[:n]
        out.append(
            held_out_rho(
                fit(pool.candidates[idx], calibrator, grades[idx], rng, seed), calibrator, pool
            )
        )
    return out


def active_curve(
    pool: Pool, calibrator: SimulatedCalibrator, grades: Array, seed: int
) -> list[float]:
    """Held-out ρ after each budget of responses chosen by cold start + disagreement."""
    rng = np.random.default_rng(seed + 1000)
    F = pool.candidates
    chosen = list(cold_start(F, ACTIVE_STEPS[0], rng))
    rho: dict[int, float] = {}
    for step, n in enumerate(ACTIVE_STEPS):
        model = fit(F[chosen], calibrator, grades[chosen], rng, seed)
        if n in BUDGETS:
            rho[n] = held_out_rho(model, calibrator, pool)
        if step + 1 < len(ACTIVE_STEPS):
            k = ACTIVE_STEPS[step + 1] - n
            picks = select_queries(F, model, k, rng, exclude=chosen, labelled_F=F[chosen])
            chosen.extend(int(i) for i in picks)
    return [rho[n] for n in BUDGETS]


def timing(pool: Pool, calibrator: SimulatedCalibrator, rng: np.random.Generator) -> float:
    """Median CPU seconds to train a 5-member ensemble on 5 000 labelled samples.

    The samples are the pool's responses resampled with ±10 % multiplicative jitter on every
    feature (neighbouring responses), graded by ``calibrator``.  CPU time of this process
    (torch runs single-threaded) is reported because the machine is shared; wall-clock
    times are printed beside it.
    """
    base = np.vstack([pool.candidates, pool.held_out])
    F = base[rng.integers(0, base.shape[0], N_TIMING)] * rng.uniform(
        0.9, 1.1, (N_TIMING, base.shape[1])
    )
    labels = LabelSet(
        F, calibrator.grade(F, rng), trajectory_ids=np.arange(N_TIMING), feature_set=EXTENDED
    )
    cpu = []
    for repeat in range(TIMING_REPEATS):
        wall, start = time.perf_counter(), time.process_time()
        model = train_cost_model(labels, config=TrainConfig(ensemble=5), seed=repeat)
        cpu.append(time.process_time() - start)
        print(
            f"  5000-sample training {repeat}: {cpu[-1]:.2f} s CPU, "
            f"{time.perf_counter() - wall:.2f} s wall, {model.provenance['epochs']} epochs, "
            f"test ρ {model.metrics['test'].spearman:.3f}"
        )
    return float(np.median(cpu))


def write_plot(curves: dict[tuple[str, str], Array]) -> None:
    """Label-efficiency curves (median and range over seeds), one panel per calibrator."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=1, cols=len(CALIBRATOR_NAMES), subplot_titles=CALIBRATOR_NAMES)
    colours = {"active": "#d62728", "random": "#1f77b4"}
    for col, name in enumerate(CALIBRATOR_NAMES, start=1):
        for strategy, colour in colours.items():
            runs = curves[(name, strategy)]
            median = np.median(runs, axis=0)
            fig.add_trace(
                go.Scatter(
                    x=list(BUDGETS),
                    y=median,
                    mode="lines+markers",
                    name=f"{strategy} ({name})",
                    line={"color": colour},
                    error_y={
                        "type": "data",
                        "symmetric": False,
                        "array": runs.max(axis=0) - median,
                        "arrayminus": median - runs.min(axis=0),
                    },
                ),
                row=1,
                col=col,
            )
        fig.update_xaxes(type="log", title_text="graded responses", row=1, col=col)
        fig.update_yaxes(title_text="held-out Spearman ρ", range=[0.4, 1.0], row=1, col=col)
    fig.update_layout(title="Cost network: label efficiency, active vs random selection")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(OUT, include_plotlyjs="cdn")


def main() -> None:
    curves: dict[tuple[str, str], list[list[float]]] = {}
    last_pool: Pool | None = None
    started = time.perf_counter()
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        pool = build_pool(rng)
        last_pool = pool
        for name in CALIBRATOR_NAMES:
            calibrator = CALIBRATORS[name]
            grades = calibrator.grade(pool.candidates, np.random.default_rng(seed + 7))
            curves.setdefault((name, "random"), []).append(
                random_curve(pool, calibrator, grades, seed)
            )
            curves.setdefault((name, "active"), []).append(
                active_curve(pool, calibrator, grades, seed)
            )
        print(f"seed {seed} done after {time.perf_counter() - started:.0f} s", file=sys.stderr)
    arrays = {key: np.asarray(runs) for key, runs in curves.items()}
    print("held-out Spearman ρ (median over seeds; min–max)")
    print(f"{'calibrator':<14}{'strategy':<9}" + "".join(f"{n:>16}" for n in BUDGETS))
    for (name, strategy), runs in sorted(arrays.items()):
        cells = "".join(f"{np.median(c):>7.3f} ({c.min():.2f}–{c.max():.2f})" for c in runs.T)
        print(f"{name:<14}{strategy:<9}{cells}")
    write_plot(arrays)
    print(f"plot: {OUT}")
    assert last_pool is not None
    train_s = timing(last_pool, CALIBRATORS[CALIBRATOR_NAMES[0]], np.random.default_rng(42))
    at_100 = BUDGETS.index(100)
    rho_active = min(float(np.median(arrays[(n, "active")][:, at_100])) for n in CALIBRATOR_NAMES)
    rho_random = min(float(np.median(arrays[(n, "random")][:, at_100])) for n in CALIBRATOR_NAMES)
    print(
        f"costmodel rho_at_100_active={rho_active:.3f} rho_at_100_random={rho_random:.3f} "
        f"train_s_5000={train_s:.2f}"
    )


if __name__ == "__main__":
    main()
