"""What a bench refinement learns from its graded runs, and what it proposes next.

The twin predicts a grade for every knob setting (the learned cost on the twin's response);
the bench grades say how wrong that prediction is where the bench has run.  The *gap*
``g_bench(a) − g_twin(a)`` is modelled per region by a Gaussian process over the knobs
(:class:`GapModel`): a constant mean (what the twin gets wrong everywhere) plus a smooth
correction with a length scale of the trust region's radius, observed with the grades' noise.
The predicted bench grade of a setting is ``g_twin(a) + gap(a)``; the next run is the safe
setting with the largest expected improvement over the incumbent's predicted bench grade
(:func:`choose_next`), and none when no setting is expected to improve by ``min_improvement``.

Evidence comes as grades and as comparisons (people compare more reliably than they
rate).  A comparison of a candidate's bench run with the incumbent's says which is better,
not by how much: :func:`comparison_delta` keeps the twin's predicted difference when the
comparison agrees with its sign and replaces it by a just-noticeable ``min_detectable``
difference the other way when it does not, so a comparison becomes a pseudo-observation of
the candidate's bench grade relative to the incumbent's.

The incumbent changes only on evidence (:func:`beats_incumbent`): the calibrators preferred
the candidate in its comparison with the incumbent (and its grades, if any, do not say the
opposite beyond their noise), or without a comparison its bench grades beat the incumbent's
by more than the standard error of the difference.  A tie — the calibrators saw no
difference on the bench — leaves the choice to the twin when the session says so
(``tie_to_twin``): the candidate is taken when the twin predicts it better, i.e. no worse
on the bench and better on the twin.  Two poor responses often tie for people while the
twin still ranks them (the learned cost keeps ordering responses beyond the graded range).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import norm

from mpctune.errors import InvalidInputError
from mpctune.tuning.knobs import N_KNOBS

FloatArray = NDArray[np.float64]

#: Prior spread of the twin-vs-bench gap's correction [grade points].
GAP_STD = 1.0
#: Settings closer than this fraction of the radius to a tried one are not proposed again.
MIN_SEPARATION = 0.15


@dataclass(frozen=True)
class Evidence:
    """One graded bench run of a region.

    Attributes
    ----------
    knobs : ndarray, shape (4,)
        Its knob setting.
    twin_grade : float
        The learned cost's predicted grade of the twin's response there.
    bench_grade : float
        The calibrators' verdict on the bench run as a grade: the mean of its grades, or
        the incumbent's plus :func:`comparison_delta` for a compared one.
    noise_std : float
        Standard deviation of ``bench_grade`` as an observation [grade points].
    """

    knobs: FloatArray
    twin_grade: float
    bench_grade: float
    noise_std: float


@dataclass(frozen=True, eq=False)
class GapModel:
    """Gaussian-process posterior of the twin-vs-bench gap over the knobs.

    Build with :meth:`fit`; an empty one predicts no gap with the prior spread.
    """

    X: FloatArray
    alpha: FloatArray
    L: FloatArray
    mean: float
    length: float
    std: float

    @classmethod
    def fit(
        cls,
        evidence: Sequence[Evidence],
        *,
        radius: float,
        gap_std: float = GAP_STD,
    ) -> GapModel:
        """Posterior given ``evidence`` (kernel length scale ``radius``, prior correction
        spread ``gap_std``; each observation with its own noise)."""
        if radius <= 0 or gap_std <= 0 or any(e.noise_std <= 0 for e in evidence):
            raise InvalidInputError("radius, gap_std and every noise_std must be > 0")
        if not evidence:
            empty = np.zeros((0, N_KNOBS))
            return cls(empty, np.zeros(0), np.zeros((0, 0)), 0.0, radius, gap_std)
        X = np.asarray(np.vstack([e.knobs for e in evidence]), dtype=np.float64)
        r = np.array([e.bench_grade - e.twin_grade for e in evidence])
        var = np.array([e.noise_std**2 for e in evidence])
        mean = float(np.sum(r / var) / np.sum(1.0 / var))
        K = _kernel(X, X, radius, gap_std) + np.diag(var)
        L = np.linalg.cholesky(K + 1e-10 * np.eye(len(X)))
        alpha = np.asarray(np.linalg.solve(L.T, np.linalg.solve(L, r - mean)), dtype=np.float64)
        return cls(X, alpha, np.asarray(L, dtype=np.float64), mean, radius, gap_std)

    def predict(self, knobs: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mean and standard deviation of the gap at ``knobs`` (shape (n, 4))."""
        A = np.atleast_2d(np.asarray(knobs, dtype=np.float64))
        if len(self.X) == 0:
            return np.zeros(len(A)), np.full(len(A), self.std)
        k = _kernel(A, self.X, self.length, self.std)
        mu = self.mean + k @ self.alpha
        v = np.linalg.solve(self.L, k.T)
        var = np.maximum(self.std**2 - np.sum(v * v, axis=0), 1e-12)
        return np.asarray(mu, dtype=np.float64), np.sqrt(var)


def _kernel(A: FloatArray, B: FloatArray, length: float, std: float) -> FloatArray:
    d2 = np.sum((A[:, None, :] - B[None, :, :]) ** 2, axis=-1)
    return np.asarray(std**2 * np.exp(-0.5 * d2 / length**2), dtype=np.float64)


def expected_improvement(mu: FloatArray, sigma: FloatArray, best: float) -> FloatArray:
    """E[max(0, g − best)] for g ~ N(mu, sigma²), elementwise [grade points]."""
    s = np.maximum(sigma, 1e-12)
    z = (mu - best) / s
    return np.asarray((mu - best) * norm.cdf(z) + s * norm.pdf(z), dtype=np.float64)


@dataclass(frozen=True)
class Choice:
    """The next run of a region, or why there is none.

    Attributes
    ----------
    index : int or None
        Index of the chosen candidate, None when nothing is worth a run.
    expected_improvement : float
        Its expected improvement over the incumbent [grade points] (the best one's if none).
    predicted : float
        Its predicted bench grade (nan if none).
    reason : str
        ``"expected improvement"``, ``"no safe candidate"`` or ``"no expected improvement"``.
    """

    index: int | None
    expected_improvement: float
    predicted: float
    reason: str


def choose_next(
    candidates: FloatArray,
    twin_grades: FloatArray,
    safe: NDArray[np.bool_],
    gap: GapModel,
    *,
    incumbent: FloatArray,
    incumbent_twin_grade: float,
    tried: FloatArray,
    radius: float,
    min_improvement: float,
) -> Choice:
    """The safe, untried candidate with the largest expected improvement over the
    incumbent's predicted bench grade (see the module docstring)."""
    mu_gap, sd = gap.predict(candidates)
    mu = twin_grades + mu_gap
    inc_gap, _ = gap.predict(incumbent[None, :])
    best = float(incumbent_twin_grade + inc_gap[0])
    ok = np.asarray(safe, dtype=bool).copy()
    if len(tried):
        dist = np.min(np.linalg.norm(candidates[:, None, :] - tried[None, :, :], axis=-1), axis=1)
        ok &= dist > MIN_SEPARATION * radius
    if not ok.any():
        return Choice(None, 0.0, math.nan, "no safe candidate")
    ei = np.where(ok, expected_improvement(mu, sd, best), -np.inf)
    i = int(np.argmax(ei))
    if ei[i] < min_improvement:
        return Choice(None, float(ei[i]), float(mu[i]), "no expected improvement")
    return Choice(i, float(ei[i]), float(mu[i]), "expected improvement")


def comparison_delta(twin_delta: float, preferred: int, min_detectable: float) -> float:
    """A comparison's pseudo-observation of (candidate − incumbent) bench grade.

    Parameters
    ----------
    twin_delta : float
        The twin's predicted difference (candidate − incumbent) [grade points].
    preferred : int
        Comparisons preferring the candidate minus those preferring the incumbent.
    min_detectable : float
        The smallest difference a comparison is taken to reveal [grade points].

    Examples
    --------
    >>> comparison_delta(0.8, 1, 0.25), comparison_delta(-0.3, 1, 0.25)
    (0.8, 0.25)
    >>> comparison_delta(0.8, -1, 0.25), comparison_delta(0.8, 0, 0.25)
    (-0.25, 0.0)
    """
    if preferred == 0:
        return 0.0
    s = 1.0 if preferred > 0 else -1.0
    return s * max(s * twin_delta, min_detectable)


def beats_incumbent(
    candidate: Sequence[float],
    incumbent: Sequence[float],
    *,
    noise_std: float,
    preferred: int = 0,
    tied: bool = False,
    twin_gain: float = 0.0,
) -> bool:
    """Whether the bench's evidence is enough to replace the incumbent by a candidate.

    Parameters
    ----------
    candidate, incumbent : sequence of float
        The calibrators' grades of each run (may be empty).
    noise_std : float
        Noise of one grade [grade points].
    preferred : int
        Comparisons of the two runs that preferred the candidate minus those that preferred
        the incumbent.
    tied : bool
        The two runs were compared and the comparisons came out even (``preferred == 0``):
        then ``twin_gain > 0`` is enough (the module docstring); False keeps the incumbent.
    twin_gain : float
        The twin's predicted grade of the candidate less the incumbent's [grade points].
    """
    if preferred < 0:
        return False
    se = noise_std * math.sqrt(1.0 / max(1, len(candidate)) + 1.0 / max(1, len(incumbent)))
    graded = bool(candidate) and bool(incumbent)
    diff = float(np.mean(candidate)) - float(np.mean(incumbent)) if graded else 0.0
    if preferred > 0 or (tied and preferred == 0 and twin_gain > 0):
        return not (graded and diff < -se)
    return graded and diff > se
