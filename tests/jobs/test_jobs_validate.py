"""The validate job in-process (no DBOS): every validation kept, default-weights baseline,
previous set compared, verdict from the higher-fidelity plant."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.features import response_features
from mpctune.jobs import tasks
from mpctune.jobs.controllers import region_entry
from mpctune.jobs.progress import ProgressReporter
from mpctune.jobs.validate import sim_options
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant import default_regions
from mpctune.sim import step_response
from mpctune.store import Store

REGION = 5


def _aggressive() -> Weights:
    # R a thousand times smaller: fine on the design model, chatters on the engine stand-in.
    d = Weights.default()
    return Weights(P=d.P, Q=d.Q, R=d.R * 1e-3)


def _store_set(store: Store, weights: Weights, cost_model_id: int, **provenance: Any) -> int:
    regions = default_regions().regions
    entries = [
        region_entry(r, regions[r].theta, weights, score_default=None, score_tuned=None)
        for r in (2, REGION)
    ]
    record = store.controller_sets.add(
        regions=entries,
        provenance={"cost_model_id": cost_model_id, **provenance},
        cost_model_id=cost_model_id,
    )
    return record.id


def _validate(store: Store, params: dict[str, Any]) -> dict[str, Any]:
    job = store.jobs.create("validate", params, None)
    reporter = ProgressReporter(store.jobs, job.id, record=False)
    return tasks.run(store, job.id, "validate", params, reporter)


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_validations_are_kept_with_default_baseline_and_verdict(
    store: Store, cost_model_id: int
) -> None:
    previous_id = _store_set(store, Weights.default(), cost_model_id)
    tuned_id = _store_set(store, _aggressive(), cost_model_id)

    fast = {"controller_set_id": tuned_id, "regions": [REGION], "eudc": False}
    first = _validate(store, fast)
    second = _validate(store, {**fast, "eudc": True})
    assert first["validation_id"] != second["validation_id"]
    stored = store.validations.list(tuned_id)
    assert [v.id for v in stored] == [second["validation_id"], first["validation_id"]]

    summary = store.validations.get(first["validation_id"]).summary
    assert summary["plants"] == ["airpath4", "wahlstrom"]
    assert summary["weight_sets"] == ["tuned", "default", "previous"]
    assert summary["previous_controller_set_id"] == previous_id
    region = default_regions().regions[REGION]
    names = summary["features"]["names"]
    for plant in ("airpath4", "wahlstrom"):
        entry = summary["per_plant"][plant]["regions"][str(REGION)]
        # The baseline is the default weights' own response on that plant, bit for bit.
        expected = response_features(step_response(region, Weights.default(), plant=plant))
        assert_allclose(entry["default"]["features"], expected.values, rtol=0, atol=0)
        assert len(entry["tuned"]["features"]) == len(names)
        # The previous set is the default tuning here: the same response as the baseline.
        assert entry["previous"]["features"] == entry["default"]["features"]
        assert all(isinstance(entry[k]["grade"], float) for k in ("tuned", "default"))
        assert all(isinstance(entry[k]["cost"], float) for k in ("tuned", "default"))
    tuned_we = summary["per_plant"]["wahlstrom"]["regions"][str(REGION)]["tuned"]
    assert any(f.endswith((":chattering", ":oscillating")) for f in tuned_we["flags"])
    verdict = summary["verdict"]
    assert verdict["fit_to_deploy"] is False and verdict["complete"] is False
    assert any(
        r.startswith(f"wahlstrom, region {REGION}:") and "flagged" in r for r in verdict["reasons"]
    )
    assert not any(r.startswith("airpath4") for r in verdict["reasons"])  # only the engine counts
    assert first["fit_to_deploy"] is False and first["reasons"] == verdict["reasons"]

    with_cycle = store.validations.get(second["validation_id"])
    eudc = with_cycle.summary["per_plant"]["wahlstrom"]["eudc"]
    assert eudc["egr_rms_ratio"] == pytest.approx(
        eudc["tuned"]["egr_rms"] / eudc["default"]["egr_rms"], rel=1e-12
    )
    assert eudc["egr_rms_ratio"] > 1.0
    assert any(
        r.startswith("wahlstrom, EUDC: EGR-rate RMS")
        for r in with_cycle.summary["verdict"]["reasons"]
    )
    assert with_cycle.series is not None
    cycle = with_cycle.series["cycles"]["wahlstrom"]
    assert len(cycle["t"]) == len(cycle["tuned"]["egr"]) == len(cycle["default"]["boost"]) <= 4001
    assert cycle["t"][-1] == pytest.approx(400.0, abs=0.1)
    plots = with_cycle.series["responses"]["airpath4"][str(REGION)]
    assert len(plots["t"]) == len(plots["tuned"]["y1"]) == len(plots["default"]["y2"]) == 251


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_default_weights_are_fit_and_plant_subset(store: Store, cost_model_id: int) -> None:
    same_id = _store_set(store, Weights.default(), cost_model_id)
    out = _validate(store, {"controller_set_id": same_id, "regions": [REGION], "eudc": False})
    summary = store.validations.get(out["validation_id"]).summary
    assert summary["previous_controller_set_id"] is None
    assert summary["weight_sets"] == ["tuned", "default"]
    assert summary["verdict"]["fit_to_deploy"] is True and summary["verdict"]["reasons"] == []
    assert "EUDC not run (eudc: false)" in summary["notes"]

    only_design = _validate(
        store,
        {"controller_set_id": same_id, "plant": "airpath4", "regions": [REGION], "eudc": False},
    )
    verdict = store.validations.get(only_design["validation_id"]).summary["verdict"]
    assert verdict["fit_to_deploy"] is None
    assert verdict["reasons"] == ["not validated on the higher-fidelity plant wahlstrom"]
    assert len(store.validations.list(same_id)) == 2


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_offset_free_sets_are_not_validated_as_nominal(store: Store, cost_model_id: int) -> None:
    nominal = store.controller_sets.get(_store_set(store, Weights.default(), cost_model_id))
    offset_free = store.controller_sets.get(
        _store_set(store, Weights.default(), cost_model_id, controller={"offset_free": True})
    )
    assert sim_options(nominal) == {"offset_free": None}
    assert sim_options(offset_free) == {"offset_free": OffsetFree()}
    tuned = store.controller_sets.get(
        _store_set(
            store,
            Weights.default(),
            cost_model_id,
            controller={"offset_free": True, "offset_free_option": {"state_noise": 0.1}},
        )
    )
    assert sim_options(tuned) == {"offset_free": OffsetFree(state_noise=0.1)}


def test_unfit_flag_kinds_come_from_the_flag_labels() -> None:
    from mpctune.jobs.verdict import verdict

    entry = {
        "tuned": {"grade": 4.2, "flags": ["y1:not_settled"], "error": None},
        "default": {"grade": 4.6, "flags": [], "error": None},
    }
    fit = verdict({"wahlstrom": {"regions": {"1": entry}, "eudc": None}}, regions_complete=True)
    # 0.4 grade points below the default is within the margin; not_settled is no unfit kind.
    assert fit["fit_to_deploy"] is True and fit["complete"] is False
    worse = {**entry, "tuned": {**entry["tuned"], "grade": 3.9}}
    unfit = verdict({"wahlstrom": {"regions": {"1": worse}, "eudc": None}}, regions_complete=True)
    assert unfit["reasons"] == [
        "wahlstrom, region 1: predicted grade 3.90 < default 4.60 (margin 0.5)"
    ]
    # Validations with the learned cost judge by it: beyond anything graded both predicted
    # grades sit near 0 while the costs still tell the tuned response is worse.
    saturated = {
        "tuned": {"grade": -0.4, "cost": 14.0, "flags": [], "error": None},
        "default": {"grade": -0.2, "cost": 10.5, "flags": [], "error": None},
    }
    judged = verdict(
        {"wahlstrom": {"regions": {"2": saturated}, "eudc": None}}, regions_complete=True
    )
    assert judged["reasons"] == [
        "wahlstrom, region 2: learned cost 14.00 > default 10.50 (margin 0.5)"
    ]
    eudc = {"tuned": {"egr_rms": 0.05}, "default": {"egr_rms": 0.02}, "egr_rms_ratio": 2.5}
    cycle = verdict({"wahlstrom": {"regions": {}, "eudc": eudc}}, regions_complete=True)
    assert cycle["complete"] is True
    assert cycle["reasons"] == [
        "wahlstrom, EUDC: EGR-rate RMS error 0.0500 is 2.50x the default weights' 0.0200"
    ]
    assert np.isclose(cycle["rule"]["max_egr_rms_ratio"], 1.0)


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_any_named_plant_can_be_validated(store: Store, cost_model_id: int) -> None:
    set_id = _store_set(store, Weights.default(), cost_model_id)
    params = {"controller_set_id": set_id, "plants": ["airpath4-lag", "airpath4"]}
    out = _validate(store, {**params, "regions": [REGION], "eudc": False})
    summary = store.validations.get(out["validation_id"]).summary
    assert summary["plants"] == ["airpath4-lag", "airpath4"]
    lagged = summary["per_plant"]["airpath4-lag"]["regions"][str(REGION)]["default"]
    design = summary["per_plant"]["airpath4"]["regions"][str(REGION)]["default"]
    # Actuator lags and delays change the default weights' response (settling, overshoot).
    assert not np.allclose(lagged["features"], design["features"], rtol=1e-3)
    assert summary["verdict"]["fit_to_deploy"] is None  # the higher-fidelity plant not run
