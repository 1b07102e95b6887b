"""Cost models (from a real trained artifact), active learning, controller sets over HTTP."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.io import loadmat

from mpctune.costmodel import CostModel, LabelSet, TrainConfig, train_cost_model
from mpctune.store.models import QueryRanking

N_FEATURES = 13


@pytest.fixture(scope="module")
def tiny_model() -> CostModel:
    """A 2-member cost model trained in a fraction of a second on a known grade rule."""
    rng = np.random.default_rng(3)
    F = rng.uniform(0.0, 1.0, (60, N_FEATURES))
    grades = np.clip(10.0 - 8.0 * F[:, 0] - 2.0 * F[:, 1], 0.0, 10.0)
    config = TrainConfig(ensemble=2, max_epochs=60, patience=20)
    return train_cost_model(LabelSet(F, grades), config=config, seed=0)


def _store_model(api: Any, model: CostModel) -> int:
    record = api.store.cost_models.add(
        "default",
        model.to_bytes(),
        {k: v.to_dict() for k, v in model.metrics.items()},
        "extended",
        {"seed": 0},
        60,
    )
    return int(record.id)


def _pool(api: Any, make_trajectory: Any, n: int = 24) -> list[int]:
    rng = np.random.default_rng(5)
    items = [
        make_trajectory(i % 12, features=rng.uniform(0, 1, N_FEATURES), key=f"pool{i}")
        for i in range(n)
    ]
    ids: list[int] = api.store.trajectories.add_many(items)
    return ids


def test_cost_model_detail_from_artifact(
    api: Any, make_trajectory: Any, tiny_model: CostModel
) -> None:
    ids = _pool(api, make_trajectory)
    for i, tid in enumerate(ids[:6]):
        for who in ("calibrator", "calibrator2"):
            api.store.labels.add(
                user_id=api.user_ids[who], trajectory_id=tid, grade=float(i), client_key=f"{i}"
            )
    model_id = _store_model(api, tiny_model)
    listed = api.client.get("/api/v1/cost-models", headers=api.auth("calibrator")).json()
    assert [m["id"] for m in listed] == [model_id] and listed[0]["version"] == 1
    detail = api.client.get(f"/api/v1/cost-models/{model_id}", headers=api.auth("engineer"))
    assert detail.status_code == 200
    body = detail.json()
    record = tiny_model.record
    assert record is not None
    assert_allclose(body["predictions"]["given"], record.given, rtol=0, atol=1e-12)
    assert_allclose(body["predictions"]["predicted"], record.predicted, rtol=0, atol=1e-12)
    assert set(body["predictions"]["split"]) <= {"train", "dev", "test"}
    assert {r["name"]: r["n_labels"] for r in body["raters"]} == {
        "calibrator": 6,
        "calibrator2": 6,
    }
    # identical grades from both raters: perfect agreement
    assert body["agreement"]["krippendorff_alpha"] == pytest.approx(1.0, abs=1e-9)
    missing = api.client.get("/api/v1/cost-models/999", headers=api.auth("engineer"))
    assert missing.status_code == 404


def _rankings(api: Any) -> int:
    from sqlalchemy import func, select

    with api.store.session() as s:
        return int(s.scalar(select(func.count(QueryRanking.id))) or 0)


def _next_id(api: Any, who: str) -> int:
    response = api.client.get("/api/v1/labelling/next", headers=api.auth(who))
    assert response.status_code == 200, response.text
    return int(response.json()["trajectory_id"])


def test_active_learning_ranking_is_cached_per_model_and_pool(
    api: Any, make_trajectory: Any, tiny_model: CostModel
) -> None:
    ids = _pool(api, make_trajectory)
    cold = _next_id(api, "calibrator")
    assert cold == ids[0] and _rankings(api) == 0
    _store_model(api, tiny_model)
    features = np.array([api.store.trajectories.get(t).features for t in ids])
    std = tiny_model.predict_with_uncertainty(features).std
    # This answer is still in cold-start order; the pool is ranked after it was sent (the
    # test client runs the background task before returning).
    _next_id(api, "calibrator")
    assert _rankings(api) == 1
    first = _next_id(api, "calibrator2")  # no lease of theirs in the way: the top item
    # the ensemble disagrees more on the chosen item than on the typical pool item
    assert std[ids.index(first)] >= np.median(std)
    _next_id(api, "calibrator2")
    assert _rankings(api) == 1  # computed once per (model, pool)
    _pool(api, make_trajectory, n=25)  # one new trajectory: the pool changed
    _next_id(api, "calibrator2")
    assert _rankings(api) == 2


def test_the_request_path_never_runs_the_cost_model(
    api: Any, make_trajectory: Any, tiny_model: CostModel
) -> None:
    from mpctune import labelling

    ids = _pool(api, make_trajectory)
    _store_model(api, tiny_model)
    found = labelling.next_item(api.store, user_id=api.user_ids["calibrator"])
    assert found is not None and found.ranking_due and found.trajectory.id == ids[0]
    assert _rankings(api) == 0  # served in cold-start order, nothing ranked
    ranking_id = labelling.ensure_ranking(api.store)
    assert ranking_id is not None and _rankings(api) == 1
    again = labelling.next_item(api.store, user_id=api.user_ids["calibrator"])
    assert again is not None and not again.ranking_due


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return np.asarray(A @ A.T + n * np.eye(n))


def _controller(api: Any) -> tuple[int, list[dict[str, Any]]]:
    rng = np.random.default_rng(11)
    regions = [
        {
            "region": r,
            "theta": [1000.0 + 100 * r, 20.0 + r],
            "P": _spd(rng, 4).tolist(),
            "Q": _spd(rng, 4).tolist(),
            "R": _spd(rng, 3).tolist(),
            "score_default": 5.0 + r,
            "score_tuned": 2.0 + r,
        }
        for r in range(12)
    ]
    t = np.linspace(0, 5, 11).tolist()
    responses = {
        "3": {
            "t": t,
            "reference": [150e3, 0.2],
            "default": {"y1": t, "y2": t},
            "tuned": {"y1": t[::-1], "y2": t},
        }
    }
    record = api.store.controller_sets.add(
        regions=regions,
        provenance={"cost_model_id": None, "plant": "airpath4", "seed": 4, "preset": "paper"},
        responses=responses,
    )
    return int(record.id), regions


def test_controller_json_and_mat(api: Any) -> None:
    cid, regions = _controller(api)
    headers = api.auth("calibrator")
    detail = api.client.get(f"/api/v1/controllers/{cid}", headers=headers).json()
    assert detail["provenance"]["preset"] == "paper" and detail["validation"] is None
    region5 = detail["regions"][5]
    assert_allclose(region5["P"], regions[5]["P"], rtol=0, atol=0)
    assert_allclose(region5["eigenvalues"]["R"], np.linalg.eigvalsh(regions[5]["R"]), rtol=1e-12)
    mat = api.client.get(f"/api/v1/controllers/{cid}.mat", headers=headers)
    assert mat.status_code == 200
    data = loadmat(io.BytesIO(mat.content))
    assert data["P"].shape == (4, 4, 12) and data["R"].shape == (3, 3, 12)
    assert data["theta"].shape == (12, 2)
    assert_allclose(data["Q"][:, :, 7], regions[7]["Q"], rtol=0, atol=0)
    assert_allclose(data["scores"][2], [7.0, 4.0], rtol=0, atol=0)
    listed = api.client.get("/api/v1/controllers", headers=headers).json()
    assert listed[0]["id"] == cid and listed[0]["n_regions"] == 12


def test_responses_and_cycle(api: Any) -> None:
    cid, _ = _controller(api)
    headers = api.auth("calibrator")
    got = api.client.get(
        f"/api/v1/controllers/{cid}/responses", params={"region": 3}, headers=headers
    )
    assert got.status_code == 200 and got.json()["tuned"]["y1"][0] == 5.0
    absent = api.client.get(
        f"/api/v1/controllers/{cid}/responses", params={"region": 4}, headers=headers
    )
    assert absent.status_code == 404
    assert api.client.get(f"/api/v1/controllers/{cid}/cycle", headers=headers).status_code == 404
    series = [0.0, 1.0, 2.0]
    api.store.controller_sets.set_validation(
        cid,
        {
            "plant": "airpath4",
            "t": series,
            "boost": series,
            "boost_ref": series,
            "egr": series,
            "egr_ref": series,
            "tracking": {"boost_rms_kpa": 1.5},
        },
    )
    cycle = api.client.get(f"/api/v1/controllers/{cid}/cycle", headers=headers).json()
    assert cycle["tracking"] == {"boost_rms_kpa": 1.5} and cycle["egr"] == series
    detail = api.client.get(f"/api/v1/controllers/{cid}", headers=headers).json()
    assert detail["validation"] == {"plant": "airpath4", "tracking": {"boost_rms_kpa": 1.5}}
