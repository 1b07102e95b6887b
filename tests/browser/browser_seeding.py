"""Test data for the browser tests, written through the store API.

Responses are analytic second-order step responses (damping and speed varied per item, a
non-minimum-phase dip on boost) with the project's own features, so the grade page has
realistic overshoot / undershoot / settling markers without running the closed loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpctune.features import EXTENDED, step_features
from mpctune.store import Role, Store, TrajectoryIn

N_SAMPLES = 251
HORIZON_S = 5.0
# Start offset of the step scenario: y0 = r + (+10 kPa, −0.03) (spec, "Step-response scenario").
STEP_OFFSET = np.array([10e3, -0.03])


@dataclass(frozen=True)
class SeededUsers:
    """Tokens of the users created for a browser test session."""

    calibrator: str
    calibrator_id: int
    engineer: str
    engineer_id: int
    admin: str


def second_order(t: np.ndarray, zeta: float, omega: float, dip: float) -> np.ndarray:
    """Unit step response of a damped second-order system plus a decaying initial dip.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time [s].
    zeta : float
        Damping ratio, 0 < ζ < 1 [-].
    omega : float
        Natural frequency [rad/s].
    dip : float
        Depth of the non-minimum-phase dip (fraction of the step) [-].

    Returns
    -------
    ndarray, shape (n,)
        Normalised response, 0 at t = 0 and → 1.
    """
    wd = omega * np.sqrt(1.0 - zeta**2)
    decay = np.exp(-zeta * omega * t)
    y = 1.0 - decay * (np.cos(wd * t) + zeta / np.sqrt(1.0 - zeta**2) * np.sin(wd * t))
    return y - dip * np.exp(-4.0 * t) * np.sin(4.0 * t)


def trajectories(rng: np.random.Generator, n: int) -> list[TrajectoryIn]:
    """``n`` closed-loop-like trajectories spread over the 12 regions."""
    t = np.linspace(0.0, HORIZON_S, N_SAMPLES)
    items = []
    for i in range(n):
        y_norm = np.column_stack(
            [
                second_order(
                    t, rng.uniform(0.35, 0.9), rng.uniform(2.5, 7.0), rng.uniform(0.0, 0.6)
                ),
                second_order(t, rng.uniform(0.35, 0.9), rng.uniform(2.5, 7.0), 0.0),
            ]
        )
        reference = np.array([106.4e3 + 8e3 * (i % 4), 0.204 - 0.01 * (i % 3)])
        y0 = reference + STEP_OFFSET
        u = np.column_stack([40 + 10 * y_norm[:, 0], 30 - 8 * y_norm[:, 1], 60 + 5 * y_norm[:, 0]])
        features = step_features(t, y_norm, u=u, feature_set=EXTENDED)
        items.append(
            TrajectoryIn(
                region=i % 12,
                source="closed_loop",
                t=t,
                y_norm=y_norm,
                y_phys=y0 + y_norm * (reference - y0),
                reference=reference,
                y0=y0,
                feature_set=EXTENDED.name,
                feature_version=EXTENDED.version,
                features=np.asarray(features.values, dtype=float),
                u=u,
                key=f"browser-seed-{i}",
            )
        )
    return items


def modelled_grade(features: np.ndarray) -> float:
    """A simple, monotone stand-in expert: 10 minus penalties on overshoot and settling."""
    named = dict(zip(EXTENDED.names, features, strict=True))
    penalty = (
        0.05 * (named["y1_overshoot"] + named["y2_overshoot"])
        + 0.03 * (named["y1_undershoot"] + named["y2_undershoot"])
        + 0.8 * (named["y1_settling_time"] + named["y2_settling_time"])
    )
    return float(np.clip(10.0 - penalty, 0.0, 10.0))


def seed_browser_data(
    store: Store, *, n_trajectories: int, n_synthetic_labels: int, seed: int = 0
) -> SeededUsers:
    """Create a calibrator, an engineer and an admin, trajectories, and synthetic labels."""
    rng = np.random.default_rng(seed)
    calibrator, cal_token = store.users.create("cal-browser", Role.CALIBRATOR)
    engineer, eng_token = store.users.create("eng-browser", Role.ENGINEER)
    _, admin_token = store.users.create("admin-browser", Role.ADMIN)
    items = trajectories(rng, n_trajectories)
    ids = store.trajectories.add_many(items)
    # Synthetic labels on the last trajectories, so a small train job has data; the grade
    # page still shows every trajectory to the calibrator (synthetic labels are no one's).
    for tid, item in list(zip(ids, items, strict=True))[-n_synthetic_labels:]:
        store.labels.add(
            user_id=None,
            trajectory_id=tid,
            grade=round(modelled_grade(item.features) * 2) / 2,
            client_key=f"browser-synthetic-{tid}",
            kind="synthetic",
        )
    return SeededUsers(cal_token, calibrator.id, eng_token, engineer.id, admin_token)
