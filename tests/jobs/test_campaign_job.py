"""The campaign job: rounds of train → tune → propose → answers, over real workers.

A test "calibrator" answers each round's items the way the Grade and Compare pages would
(a grade per grade item, a comparison per compare item), with a simulated calibrator's
grades.  Checked: the rounds' child jobs and items, the status the API shows, the Grade
page serving a round's items first, and a worker killed mid-round resuming the round
without losing or duplicating an item.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from mpctune.campaign import EvidenceConfig
from mpctune.costmodel import CostModel
from mpctune.errors import ConflictError, InvalidInputError
from mpctune.jobs.campaign import campaign_status, parse_params, submit_campaign
from mpctune.jobs.campaign_round import rebuild_ledger
from mpctune.store import JobStatus, Store, TrajectoryIn, TrajectorySource
from mpctune.store.campaigns import add_round_items, load_state, send_back

from .conftest import Workers, is_finished, wait_for

#: A campaign small enough for CI: two regions, a tiny tuning budget, two rounds.
SMALL = {
    "rounds": 2,
    "budget": 6,
    "regions": [1, 7],
    "n_initial": 3,
    "iterations": 2,
    "n_restarts": 1,
    "ensemble": 2,
    "n_local": 2,
    "round_timeout_s": 300.0,
    "seed": 3,
}


def _responses(n: int, seed: int) -> list[TrajectoryIn]:
    from mpctune.features import EXTENDED, response_features
    from mpctune.mpc import random_weights
    from mpctune.plant import default_regions
    from mpctune.sim import step_response

    rng = np.random.default_rng(seed)
    regions = default_regions().regions
    out = []
    for i in range(n):
        r = step_response(regions[(1, 7)[i % 2]], random_weights(rng))
        out.append(
            TrajectoryIn(
                region=r.region_index,
                source=TrajectorySource.CLOSED_LOOP,
                t=r.t,
                y_norm=r.y_norm,
                y_phys=r.y,
                reference=r.reference,
                y0=r.y0,
                feature_set=EXTENDED.name,
                feature_version=EXTENDED.version,
                features=response_features(r, EXTENDED).values,
                u=r.u,
                weights=r.weights.to_dict(),
                key=f"seed{seed}:{i}",
            )
        )
    return out


def _calibrator() -> object:
    from mpctune.expert import CALIBRATORS

    return CALIBRATORS["balanced"]


def _seed_labels(store: Store, n: int = 14) -> int:
    """``n`` graded closed-loop responses (the cold start); returns the grader's user id."""
    user, _ = store.users.create("grader", "calibrator")
    cal = _calibrator()
    ids = store.trajectories.add_many(_responses(n, seed=1))
    rng = np.random.default_rng(0)
    for tid in ids:
        F = store.trajectories.get(tid).features[None, :]
        grade = float(np.clip(cal.grade(F, rng)[0], 0, 10))  # type: ignore[attr-defined]
        store.labels.add(user_id=user.id, trajectory_id=tid, grade=grade, client_key=f"c{tid}")
    return user.id


class Answerer:
    """Answers every item of the current round (grades and comparisons), in a thread."""

    def __init__(self, store: Store, job_id: int, user_id: int) -> None:
        self.store, self.job_id, self.user_id = store, job_id, user_id
        self.paused = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.rng = np.random.default_rng(5)
        self.answered: set[tuple[int, int, str]] = set()

    def __enter__(self) -> Answerer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        while not self._stop.wait(0.3):
            if self.paused.is_set():
                continue
            state = load_state(self.store, self.job_id) or {"rounds": []}
            for r in state["rounds"]:
                for k, item in enumerate(r.get("items") or []):
                    self._answer(int(r["round"]), k, item)

    def _answer(self, round: int, k: int, item: dict[str, object]) -> None:
        ident = (round, k, str(item["kind"]))
        if ident in self.answered:
            return
        cal = _calibrator()
        tid = int(item["trajectory_id"])  # type: ignore[call-overload]
        F = self.store.trajectories.get(tid).features[None, :]
        if item["kind"] == "grade":
            grade = float(np.clip(cal.grade(F, self.rng)[0], 0, 10))  # type: ignore[attr-defined]
            key = f"g{round}-{k}"
            try:
                self.store.labels.add(
                    user_id=self.user_id, trajectory_id=tid, grade=grade, client_key=key
                )
            except ConflictError:  # this person graded the response already (grade + compare)
                other, _ = self.store.users.create(f"second-{round}-{k}", "calibrator")
                self.store.labels.add(
                    user_id=other.id, trajectory_id=tid, grade=grade, client_key=key
                )
        else:
            against = item.get("against")
            if against is None:
                return
            Fb = self.store.trajectories.get(int(against)).features[None, :]  # type: ignore[call-overload]
            outcome = str(cal.prefer(F, Fb, self.rng)[0])  # type: ignore[attr-defined]
            self.store.comparisons.add(
                user_id=self.user_id,
                a_id=tid,
                b_id=int(against),  # type: ignore[call-overload]
                outcome=outcome,
                client_key=f"c{round}-{k}",
            )
        self.answered.add(ident)


@pytest.fixture
def seeded(store: Store) -> int:
    return _seed_labels(store)


# ---------------------------------------------------------------- no worker needed


def test_params_are_validated_with_field_names() -> None:
    with pytest.raises(InvalidInputError, match=r"params\.budget"):
        parse_params({"budget": 0})
    with pytest.raises(InvalidInputError, match=r"params\.regions"):
        parse_params({"regions": [3, 3]})
    with pytest.raises(InvalidInputError, match=r"params\.colour"):
        parse_params({"colour": "red"})
    with pytest.raises(InvalidInputError, match=r"params\.plant_set"):
        parse_params({"plant_set": "sturdy"})
    assert parse_params({}).train_params(3, 1).rater_effects  # rounds fit rater effects
    with pytest.raises(InvalidInputError, match=r"params\.model_error"):
        parse_params({"model_error": -0.1})
    assert parse_params({}).evidence() == EvidenceConfig()
    assert parse_params({"model_error": 0.0}).evidence().model_error == 0.0
    robust = parse_params({"plant_set": "robust"})
    assert robust.tune_params(7, 1).plant_set == "robust"
    assert robust.resolved_plant_set().guard
    params = parse_params({"rounds": 3, "budget": 10})
    # What is left of the budget over the rounds left, at least one item while any is left.
    assert [params.items_for_round(r, a) for r, a in ((1, 0), (2, 4), (3, 7), (3, 10))] == [
        4,
        3,
        3,
        0,
    ]


def test_a_campaign_needs_labels_to_train_on(store: Store) -> None:
    with pytest.raises(ConflictError, match="labels"):
        submit_campaign(store, params=SMALL, submitted_by=None)


def test_round_items_are_stored_once_and_served_first(
    store: Store, seeded: int, cost_model_id: int
) -> None:
    from mpctune.api import create_app
    from mpctune.settings import Settings

    items = _responses(3, seed=9)
    items = [
        TrajectoryIn(**{**i.__dict__, "key": f"campaign99:r1:{i.region}:{k}", "job_id": None})
        for k, i in enumerate(items)
    ]
    ids = add_round_items(store, items, grade_first=[items[2].key, items[1].key])  # type: ignore[list-item]
    again = add_round_items(store, items, grade_first=[items[2].key])  # type: ignore[list-item]
    assert again == ids  # a re-run of the round stores nothing twice
    assert store.trajectories.count() == 14 + 3

    settings = Settings(database_url=str(store.database.engine.url), frontend_dir=Path("none"))
    _, token = store.users.create("fresh", "calibrator")
    auth = {"Authorization": f"Bearer {token}"}
    with TestClient(create_app(store=store, settings=settings)) as client:
        got = client.get("/api/v1/labelling/next", headers=auth)
        assert got.status_code == 200, got.text
        assert got.json()["trajectory_id"] == ids[2]  # the round's first grade item
        pair = client.get("/api/v1/labelling/pair", headers=auth)
        assert pair.status_code == 200, pair.text
        assert pair.json()["a"]["trajectory_id"] == ids[0]  # first in the Compare page's order
        send_back(store, [ids[0]])  # answered: the next item comes first
        pair = client.get("/api/v1/labelling/pair", headers=auth)
        assert pair.json()["a"]["trajectory_id"] == ids[1]


# ---------------------------------------------------------------- with workers


def _wait_state(
    store: Store, job_id: int, done: object, timeout_s: float, workers: Workers
) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        state = load_state(store, job_id) or {"rounds": []}
        if done(state):  # type: ignore[operator]
            return state
        job = store.jobs.get(job_id)
        assert not job.status.is_terminal, f"{job}\n{workers.logs()[-4000:]}"
        assert time.monotonic() < deadline, f"{state}\n{workers.logs()[-4000:]}"
        time.sleep(0.05)


def _delivered(round: int) -> object:
    return lambda s: any(int(r["round"]) == round and r.get("items") for r in s["rounds"])


@pytest.fixture
def one_backend(database_url: str) -> None:
    if not database_url.startswith("sqlite"):
        pytest.skip("runs on SQLite; the engine's PostgreSQL path is the fault suite's")


@pytest.mark.slow
def test_campaign_rounds_run_to_a_delivered_set(
    store: Store, workers: Workers, seeded: int, one_backend: None
) -> None:
    workers.start("w0")
    # A cheap plant set (design model and a lagged one, guarded) exercises the rounds'
    # plant-set path; the other worker tests run without one.
    plants = {"plants": ["airpath4", "airpath4-lag"], "guard": True, "name": "pair"}
    job = submit_campaign(store, params={**SMALL, "plant_set": plants}, submitted_by=None)
    with Answerer(store, job.id, seeded):
        done = wait_for(store, job.id, is_finished, timeout_s=400, describe=workers.logs)
    assert done.status is JobStatus.SUCCEEDED, done.error
    state = load_state(store, job.id)
    assert state is not None
    rounds = state["rounds"]
    # Two feedback rounds, then the final train + tune + delivery (the budget may stop it
    # sooner: 6 answers over two rounds).
    assert [int(r["round"]) for r in rounds] == list(range(1, len(rounds) + 1))
    assert rounds[-1]["final"] and 2 <= len(rounds) <= 3
    # Every item answered; one item per (kind, response), so at most the budget.
    n_items = sum(len(r["items"]) for r in rounds[:-1])
    assert 0 < n_items <= SMALL["budget"]
    assert all(
        len({(i["kind"], i["trajectory_id"]) for i in r["items"]}) == len(r["items"])
        for r in rounds
    )
    # One train and one tune child per round, each succeeded.
    children = [j for j in store.jobs.list() if j.id != job.id]
    assert sorted(j.kind for j in children) == sorted(["train", "tune"] * len(rounds))
    assert all(j.status is JobStatus.SUCCEEDED for j in children)
    # Every item is a stored trajectory of the campaign, each response once.
    stored = store.trajectories.list(job_id=job.id)
    item_ids = {int(i["trajectory_id"]) for r in rounds for i in r["items"]}
    assert {t.id for t in stored} == item_ids
    assert len({t.key for t in stored}) == len(stored)
    # The delivered set: one entry per region, with how sure each is.
    assert done.result is not None
    controller = store.controller_sets.get(int(done.result["controller_set_id"]))
    assert [e["region"] for e in controller.regions] == SMALL["regions"]
    assert controller.provenance["plant_set"]["name"] == "pair"
    assert all(j.params.get("plant_set") == plants for j in children if j.kind == "tune")
    status = campaign_status(store, done)
    assert status["answers"] == n_items and status["grades_wanted"] == 0
    assert [r["status"] for r in status["regions"]] == ["delivered", "delivered"]
    assert all(0.0 <= r["confidence"] <= 1.0 for r in status["regions"])
    assert status["stop_reason"] in ("budget", "rounds")
    # The rounds' ledger names raters as the train job does, so the final model's rater
    # effects apply to the answers when they score the shown responses.
    ledger, _ = rebuild_ledger(store, rounds[:-1])
    final = CostModel.from_bytes(store.cost_models.get(int(rounds[-1]["cost_model_id"])).artifact)
    raters = {g.rater for g in ledger.grades} | {c.rater for c in ledger.comparisons_given}
    assert raters and raters <= set(final.provenance["rater_effects"]["raters"])


@pytest.mark.slow
def test_a_worker_killed_mid_round_resumes_it_without_losing_or_duplicating_items(
    store: Store, workers: Workers, seeded: int, one_backend: None
) -> None:
    workers.start("w0")
    job = submit_campaign(store, params=SMALL, submitted_by=None)
    with Answerer(store, job.id, seeded) as answerer:
        answerer.paused.set()
        state = _wait_state(store, job.id, _delivered(1), 300, workers)
        items = list(state["rounds"][0]["items"])
        # Part of the round answered, then the worker dies while the round waits.
        for k, item in enumerate(items[:2]):
            answerer._answer(1, k, item)
        workers.kill("w0")
        assert store.jobs.get(job.id).status is JobStatus.RUNNING
        before = {t.key: t.id for t in store.trajectories.list(job_id=job.id)}

        workers.start("w0")  # same executor id: recovers the campaign's workflow
        answerer.paused.clear()
        _wait_state(store, job.id, _delivered(2), 300, workers)
        done = wait_for(store, job.id, is_finished, timeout_s=400, describe=workers.logs)
    assert done.status is JobStatus.SUCCEEDED, done.error
    state = load_state(store, job.id)
    assert state is not None
    assert state["rounds"][0]["items"] == items  # round 1 resumed, not re-proposed
    after = {t.key: t.id for t in store.trajectories.list(job_id=job.id)}
    assert all(after[k] == i for k, i in before.items())  # stored once, kept
    assert len(after) == len({int(i["trajectory_id"]) for r in state["rounds"] for i in r["items"]})
    kinds = [j.kind for j in store.jobs.list() if j.id != job.id]
    assert sorted(kinds) == sorted(["train", "tune"] * len(state["rounds"]))  # no child twice
    # The answers given before the kill count: the round needed only the rest.
    n_items = sum(len(r["items"]) for r in state["rounds"])
    assert campaign_status(store, done)["answers"] == n_items


@pytest.mark.slow
def test_cancelling_a_campaign_cancels_its_running_round(
    store: Store, workers: Workers, seeded: int, one_backend: None
) -> None:
    from mpctune.jobs.service import cancel_job

    workers.start("w0")
    job = submit_campaign(store, params=SMALL, submitted_by=None)
    _wait_state(store, job.id, _delivered(1), 300, workers)
    cancel_job(store, job_id=job.id)
    done = wait_for(store, job.id, is_finished, timeout_s=60, describe=workers.logs)
    assert done.status is JobStatus.CANCELLED
    time.sleep(1.0)
    assert store.jobs.get(job.id).status is JobStatus.CANCELLED  # no late write won
    assert not [j for j in store.jobs.list() if not j.status.is_terminal]


@pytest.fixture
def client(store: Store) -> Iterator[tuple[TestClient, dict[str, str]]]:
    from mpctune.api import create_app
    from mpctune.settings import Settings

    settings = Settings(database_url=str(store.database.engine.url), frontend_dir=Path("none"))
    _, token = store.users.create("eng", "engineer")
    with TestClient(create_app(store=store, settings=settings)) as c:
        yield c, {"Authorization": f"Bearer {token}"}


def test_campaign_routes(
    store: Store, seeded: int, client: tuple[TestClient, dict[str, str]]
) -> None:
    c, auth = client
    bad = c.post("/api/v1/campaigns", json={"params": {"rounds": 0}}, headers=auth)
    assert bad.status_code == 422 and "params.rounds" in bad.text
    made = c.post("/api/v1/campaigns", json={"params": SMALL, "client_key": "k1"}, headers=auth)
    assert made.status_code == 202, made.text
    body = made.json()
    assert body["job"]["kind"] == "campaign" and body["round"] == 0 and body["phase"] == "queued"
    again = c.post("/api/v1/campaigns", json={"params": SMALL, "client_key": "k1"}, headers=auth)
    assert again.json()["job"]["id"] == body["job"]["id"]
    one = c.get(f"/api/v1/campaigns/{body['job']['id']}", headers=auth)
    assert one.status_code == 200 and one.json()["budget"] == SMALL["budget"]
    listed = c.get("/api/v1/campaigns", headers=auth).json()
    assert [x["job"]["id"] for x in listed] == [body["job"]["id"]]
    other = store.jobs.create("train", {}, None)
    assert c.get(f"/api/v1/campaigns/{other.id}", headers=auth).status_code == 404
    cancelled = c.post(f"/api/v1/campaigns/{body['job']['id']}/cancel", headers=auth)
    assert cancelled.status_code == 202 and cancelled.json()["job"]["status"] == "cancelled"
    assert c.get("/api/v1/campaigns/999", headers=auth).status_code == 404
