"""The demo's feedback campaign: started over REST, answered through the labelling API.

The simulated calibrator does what a person at the Grade and Compare pages does — grade
what ``GET /labelling/next`` serves, compare what ``GET /labelling/pair`` serves — whenever
the campaign says answers are wanted (``GET /campaigns/{id}``), and nothing else: the
campaign's own ranking puts its items in front of them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpctune.conventions import GRADE_MAX, GRADE_MIN
from mpctune.demo.client import JobFailedError, ServiceClient

Progress = Callable[[str, float, str], None]
#: Seconds the simulated calibrator spends on a comparison (faster than any person).
COMPARE_PACE_S = 0.6


@dataclass(frozen=True)
class CampaignRun:
    """What the demo's campaign did: its final status and the calibrator's answers."""

    status: dict[str, Any]
    grades: int
    comparisons: int


def _features(item: dict[str, Any], calibrator: Any) -> np.ndarray:
    from mpctune.features import features_from_mapping

    values = dict(zip(item["features"]["names"], item["features"]["values"], strict=True))
    return features_from_mapping(values, calibrator.feature_set)[None, :]


def grade_next(client: ServiceClient, calibrator: Any, rng: np.random.Generator) -> bool:
    """Grade what the Grade page would show next; False when nothing is left."""
    item = client.get("/labelling/next")
    if item is None:
        return False
    given = calibrator.grade(_features(item, calibrator), rng)[0]
    grade = float(np.clip(given, GRADE_MIN, GRADE_MAX))
    key = f"demo-{item['trajectory_id']}-{rng.integers(1 << 40)}"
    client.post(
        "/labels", {"trajectory_id": item["trajectory_id"], "grade": grade, "client_key": key}
    )
    return True


def compare_next(client: ServiceClient, calibrator: Any, rng: np.random.Generator) -> bool:
    """Compare the pair the Compare page would show next; False when none is left."""
    pair = client.get("/labelling/pair")
    if pair is None:
        return False
    a, b = pair["a"], pair["b"]
    outcome = str(calibrator.prefer(_features(a, calibrator), _features(b, calibrator), rng)[0])
    body = {
        "a_id": a["trajectory_id"],
        "b_id": b["trajectory_id"],
        "outcome": outcome,
        "client_key": f"demo-cmp-{rng.integers(1 << 40)}",
    }
    client.post("/comparisons", body)
    return True


def run_campaign(
    engineer: ServiceClient,
    grader: ServiceClient,
    params: dict[str, Any],
    calibrator: Any,
    rng: np.random.Generator,
    progress: Progress,
    *,
    poll_s: float = 0.5,
    timeout_s: float = 3600.0,
) -> CampaignRun:
    """Start a campaign and answer its rounds until it ends (JobFailedError unless it
    succeeds)."""
    campaign_id = int(engineer.post("/campaigns", {"params": params})["job"]["id"])
    grades = comparisons = 0
    deadline = time.monotonic() + timeout_s
    while True:
        status: dict[str, Any] = engineer.get(f"/campaigns/{campaign_id}")
        job = status["job"]
        progress("campaign", float(job["progress"]), str(job["message"]))
        if job["status"] in ("succeeded", "failed", "cancelled"):
            if job["status"] != "succeeded":
                raise JobFailedError(f"campaign {campaign_id} {job['status']}: {job['error']}")
            return CampaignRun(status, grades, comparisons)
        if time.monotonic() > deadline:
            raise JobFailedError(f"campaign {campaign_id} still running after {timeout_s} s")
        grade_wanted = int(status["wanted_on_grade_page"]) > 0
        compare_wanted = int(status["wanted_on_compare_page"]) > 0
        if grade_wanted and grade_next(grader, calibrator, rng):
            grades += 1
        elif compare_wanted and compare_next(grader, calibrator, rng):
            comparisons += 1
            # A person's pace (seconds per pair) lets the campaign move an answered item
            # back before the next pair is drawn (it looks every WAIT_POLL_S).
            time.sleep(COMPARE_PACE_S)
        else:
            time.sleep(poll_s)  # nothing wanted, or nothing to show: the deadline closes it
