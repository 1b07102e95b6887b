"""Validations over HTTP: controller detail with verdict and history, the validation routes,
responses per plant, cycle, .mat export fields, /plants, and the new job-parameter 422s.

The stored validation is computed once by the validate job's own code
(:func:`mpctune.jobs.validate.run_validation`, one region, both plants, EUDC) so the routes
serve exactly what the job stores.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.io import loadmat

from mpctune.jobs.controllers import region_entry
from mpctune.jobs.params import ValidateParams
from mpctune.jobs.validate import run_validation
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.store import Store, open_store

REGION = 5
JSON = dict[str, Any]


def _entries(weights: Weights) -> list[JSON]:
    regions = default_regions().regions
    return [
        region_entry(r, regions[r].theta, weights, score_default=None, score_tuned=None)
        for r in (2, REGION)
    ]


def _chattering() -> Weights:
    d = Weights.default()
    return Weights(P=d.P, Q=d.Q, R=d.R * 1e-3)


@pytest.fixture(scope="module")
def validation() -> tuple[JSON, JSON]:
    """(summary, series) of a chattering set on both plants, region 5, with the EUDC."""
    scratch: Store = open_store("sqlite://")
    record = scratch.controller_sets.add(regions=_entries(_chattering()), provenance={})
    params = ValidateParams(controller_set_id=record.id, regions=[REGION], eudc=True)
    out = run_validation(scratch, record, params, lambda fraction, message: None)
    scratch.close()
    return out


def _stored(api: Any, validation: tuple[JSON, JSON], n: int = 1) -> tuple[int, list[int]]:
    cid = api.store.controller_sets.add(regions=_entries(_chattering()), provenance={}).id
    summary, series = validation
    ids = [
        api.store.validations.add(cid, plants=summary["plants"], summary=summary, series=series).id
        for _ in range(n)
    ]
    return cid, ids


def test_detail_shows_latest_verdict_and_every_validation(
    api: Any, validation: tuple[JSON, JSON]
) -> None:
    cid, (first, second) = _stored(api, validation, n=2)
    headers = api.auth("calibrator")
    detail = api.client.get(f"/api/v1/controllers/{cid}", headers=headers).json()
    assert [v["id"] for v in detail["validations"]] == [second, first]
    verdict = detail["verdict"]
    assert verdict["fit_to_deploy"] is False and verdict["plant"] == "wahlstrom"
    assert any(r.startswith(f"wahlstrom, region {REGION}:") for r in verdict["reasons"])
    assert any(r.startswith("wahlstrom, EUDC:") for r in verdict["reasons"])
    latest = detail["latest_validation"]
    assert latest["id"] == second and latest["series"] is None
    assert set(latest["per_plant"]) == {"airpath4", "wahlstrom"}
    entry = latest["per_plant"]["wahlstrom"]["regions"][str(REGION)]
    assert set(entry) == {"tuned", "default"}  # no earlier set: no "previous"
    assert len(entry["tuned"]["features"]) == len(latest["features"]["names"])
    listed = api.client.get("/api/v1/controllers", headers=headers).json()
    assert listed[0]["id"] == cid and listed[0]["fit_to_deploy"] is False
    assert listed[0]["validated"] is True


def test_validation_routes(api: Any, validation: tuple[JSON, JSON]) -> None:
    cid, (vid,) = _stored(api, validation)
    other, _ = _stored(api, validation)
    headers = api.auth("calibrator")
    base = f"/api/v1/controllers/{cid}/validations"
    listed = api.client.get(base, headers=headers).json()
    assert [v["id"] for v in listed] == [vid] and listed[0]["plants"] == ["airpath4", "wahlstrom"]
    assert listed[0]["fit_to_deploy"] is False and listed[0]["legacy"] is False
    one = api.client.get(f"{base}/{vid}", headers=headers).json()
    assert one["series"] is None and one["regions"] == [REGION] and one["eudc"] is True
    full = api.client.get(f"{base}/{vid}", params={"include_series": True}, headers=headers)
    cycles = full.json()["series"]["cycles"]
    assert set(cycles) == {"airpath4", "wahlstrom"} and len(cycles["wahlstrom"]["t"]) <= 4001
    wrong_set = api.client.get(f"/api/v1/controllers/{other}/validations/{vid}", headers=headers)
    assert wrong_set.status_code == 404
    assert api.client.get("/api/v1/controllers/999/validations", headers=headers).status_code == 404
    assert api.client.get(f"{base}/999", headers=headers).status_code == 404
    assert api.client.get(base).status_code == 401


def test_responses_per_plant(api: Any, validation: tuple[JSON, JSON]) -> None:
    cid, (vid,) = _stored(api, validation)
    headers = api.auth("calibrator")
    url = f"/api/v1/controllers/{cid}/responses"
    by_plant = {}
    for plant in ("airpath4", "wahlstrom"):
        got = api.client.get(url, params={"plant": plant}, headers=headers)
        assert got.status_code == 200, got.text
        body = got.json()
        assert body["plant"] == plant and body["validation_id"] == vid
        assert body["region"] == REGION and body["regions"] == [REGION]
        assert len(body["t"]) == len(body["tuned"]["y1"]) == len(body["default"]["y2"]) == 251
        by_plant[plant] = body
    # The same default weights give different responses on the two plants.
    diff = np.abs(
        np.subtract(by_plant["wahlstrom"]["default"]["y1"], by_plant["airpath4"]["default"]["y1"])
    )
    assert diff.max() > 1e-3
    unknown = api.client.get(url, params={"plant": "mars"}, headers=headers)
    assert unknown.status_code == 422 and "plant" in unknown.json()["detail"]
    never = api.client.get(url, params={"plant": "airpath4-lag"}, headers=headers)
    assert never.status_code == 404
    absent = api.client.get(url, params={"plant": "wahlstrom", "region": 0}, headers=headers)
    assert absent.status_code == 404


def test_cycle_tuned_and_default(api: Any, validation: tuple[JSON, JSON]) -> None:
    cid, (vid,) = _stored(api, validation)
    headers = api.auth("calibrator")
    summary = validation[0]
    for plant in ("airpath4", "wahlstrom"):
        got = api.client.get(
            f"/api/v1/controllers/{cid}/cycle", params={"plant": plant}, headers=headers
        ).json()
        assert got["plant"] == plant and got["validation_id"] == vid
        assert got["tracking"] == summary["per_plant"][plant]["eudc"]["tuned"]
        assert got["default"]["tracking"] == summary["per_plant"][plant]["eudc"]["default"]
        assert len(got["t"]) == len(got["egr"]) == len(got["default"]["egr"])
    first = api.client.get(f"/api/v1/controllers/{cid}/cycle", headers=headers).json()
    assert first["plant"] == "airpath4"  # the validation's first plant


def test_mat_carries_verdict_and_comparison(api: Any, validation: tuple[JSON, JSON]) -> None:
    cid, _ = _stored(api, validation)
    mat = api.client.get(f"/api/v1/controllers/{cid}.mat", headers=api.auth("calibrator"))
    data = loadmat(io.BytesIO(mat.content), squeeze_me=True, struct_as_record=False)
    assert data["P"].shape == (4, 4, 2)  # the existing layout is untouched
    assert data["fit_to_deploy"] == 0.0
    summary = validation[0]
    reasons = [str(r) for r in np.atleast_1d(data["verdict_reasons"])]
    assert reasons == summary["verdict"]["reasons"]
    v = data["validation"]
    assert [str(p) for p in v.plants] == ["airpath4", "wahlstrom"]
    assert v.grades.shape == (2, 3, 2)
    assert np.isnan(v.grades).all()  # this set names no cost model: no predicted grades
    we = summary["per_plant"]["wahlstrom"]["eudc"]
    assert_allclose(v.egr_rms[1], [we["tuned"]["egr_rms"], we["default"]["egr_rms"]], rtol=1e-15)
    assert_allclose(v.egr_rms_ratio[1], we["egr_rms_ratio"], rtol=1e-15)
    bare = api.store.controller_sets.add(regions=_entries(Weights.default()), provenance={}).id
    empty = loadmat(
        io.BytesIO(
            api.client.get(
                f"/api/v1/controllers/{bare}.mat", headers=api.auth("calibrator")
            ).content
        )
    )
    assert np.isnan(empty["fit_to_deploy"]).all()


def test_plants_lists_named_plants_and_sets(api: Any) -> None:
    from mpctune.plant.plantset import NAMED_PLANT_SETS, NAMED_PLANTS

    body = api.client.get("/api/v1/plants", headers=api.auth("calibrator")).json()
    assert [p["name"] for p in body["plants"]] == list(NAMED_PLANTS)
    assert all(p["description"] for p in body["plants"])
    assert {s["name"]: s["plants"] for s in body["plant_sets"]} == {
        name: list(s.names) for name, s in NAMED_PLANT_SETS.items()
    }
    assert body["validation_default"] == ["airpath4", "wahlstrom"]
    assert body["higher_fidelity"] == "wahlstrom"
    assert api.client.get("/api/v1/plants").status_code == 401


@pytest.mark.parametrize(
    ("kind", "params", "field"),
    [
        ("validate", {"controller_set_id": 1, "plants": []}, "params.plants"),
        ("validate", {"controller_set_id": 1, "plants": ["mars"]}, "params.plants"),
        ("validate", {"controller_set_id": 1, "plants": ["wahlstrom"] * 2}, "params.plants"),
        ("validate", {"controller_set_id": 1, "plant": "mars"}, "params.plant"),
        ("validate", {"controller_set_id": 1, "plant": "airpath4", "plants": []}, "params.plants"),
        ("validate", {"controller_set_id": 1, "regions": [12]}, "params.regions"),
        ("validate", {"controller_set_id": 1, "eudc": "maybe"}, "params.eudc"),
        ("tune", {"plant_set": "everything"}, "params.plant_set"),
        ("tune", {"plant_set": {"plants": ["airpath4", "airpath4"]}}, "params.plant_set"),
        ("tune", {"plant_set": "robust", "aggregate": "median"}, "params.aggregate"),
        ("tune", {"aggregate": "worst"}, "aggregate"),
        ("tune", {"offset_free": "yes"}, "params.offset_free"),
    ],
)
def test_new_job_params_give_422_naming_the_field(
    api: Any, kind: str, params: JSON, field: str
) -> None:
    bad = api.client.post(
        "/api/v1/jobs", json={"kind": kind, "params": params}, headers=api.auth("engineer")
    )
    assert bad.status_code == 422, bad.text
    assert field in bad.json()["detail"]
    assert api.store.jobs.list() == []


def test_new_job_params_are_accepted_and_defaulted(api: Any) -> None:
    headers = api.auth("engineer")
    # submit checks that what the jobs need exists (a cost model, the controller set)
    api.store.cost_models.add(
        "m", b"not read at submit", metrics={}, feature_set="extended", provenance={}, n_labels=40
    )
    set_id = api.store.controller_sets.add(
        regions=[
            region_entry(0, [1000.0, 40.0], Weights.default(), score_default=None, score_tuned=None)
        ],
        provenance={},
    ).id
    tune = api.client.post(
        "/api/v1/jobs",
        json={
            "kind": "tune",
            "params": {"plant_set": "robust", "aggregate": "worst", "offset_free": True},
        },
        headers=headers,
    )
    assert tune.status_code == 202, tune.text
    p = tune.json()["params"]
    assert (p["plant_set"], p["aggregate"], p["offset_free"]) == ("robust", "worst", True)
    validate = api.client.post(
        "/api/v1/jobs",
        json={"kind": "validate", "params": {"controller_set_id": set_id}},
        headers=headers,
    )
    assert validate.status_code == 202, validate.text
    assert validate.json()["params"]["plants"] is None and validate.json()["params"]["eudc"] is True
