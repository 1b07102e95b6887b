"""The validations contract over SQLite and PostgreSQL: every validation kept, one per job,
newest first; the 0003 migration copies the old single slot into the table."""

from __future__ import annotations

from typing import Any

import pytest
from sqlalchemy import text

from mpctune.errors import InvalidInputError, NotFoundError
from mpctune.store import Store, open_store
from mpctune.store.database import create_store_engine, migrate


def _regions() -> list[dict[str, Any]]:
    eye4 = [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]
    eye3 = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    return [{"region": 0, "theta": [1500.0, 20.0], "P": eye4, "Q": eye4, "R": eye3}]


def _summary(fit: bool) -> dict[str, Any]:
    return {"verdict": {"fit_to_deploy": fit, "reasons": [] if fit else ["worse"]}}


def test_every_validation_is_kept_newest_first(store: Store) -> None:
    cs = store.controller_sets.add(regions=_regions(), provenance={})
    job_a = store.jobs.create("validate", {}, None)
    job_b = store.jobs.create("validate", {}, None)
    a = store.validations.add(
        cs.id, plants=["airpath4"], summary=_summary(True), series={"x": [1]}, job_id=job_a.id
    )
    b = store.validations.add(
        cs.id, plants=["airpath4", "wahlstrom"], summary=_summary(False), job_id=job_b.id
    )
    assert b.id > a.id
    listed = store.validations.list(cs.id)
    assert [v.id for v in listed] == [b.id, a.id]
    assert all(v.series is None for v in listed)  # list leaves the plot arrays out
    assert store.validations.list(cs.id, with_series=True)[1].series == {"x": [1]}
    got = store.validations.get(a.id, controller_set_id=cs.id)
    assert got.plants == ["airpath4"] and got.summary == _summary(True)
    assert got.job_id == job_a.id and got.created_at.tzinfo is not None
    latest = store.validations.latest(cs.id)
    assert latest is not None and latest.id == b.id and latest.plants == ["airpath4", "wahlstrom"]


def test_one_validation_per_job(store: Store) -> None:
    cs = store.controller_sets.add(regions=_regions(), provenance={})
    job = store.jobs.create("validate", {}, None)
    first = store.validations.add(cs.id, plants=["airpath4"], summary={}, job_id=job.id)
    again = store.validations.add(cs.id, plants=["wahlstrom"], summary={"x": 1}, job_id=job.id)
    assert again == first
    assert len(store.validations.list(cs.id)) == 1


def test_validation_errors(store: Store) -> None:
    cs = store.controller_sets.add(regions=_regions(), provenance={})
    other = store.controller_sets.add(regions=_regions(), provenance={})
    with pytest.raises(NotFoundError, match="controller set 999"):
        store.validations.add(999, plants=["airpath4"], summary={})
    with pytest.raises(InvalidInputError, match="plants"):
        store.validations.add(cs.id, plants=[], summary={})
    v = store.validations.add(cs.id, plants=["airpath4"], summary={})
    with pytest.raises(NotFoundError, match=f"validation {v.id} of set {other.id}"):
        store.validations.get(v.id, controller_set_id=other.id)
    with pytest.raises(NotFoundError):
        store.validations.get(v.id + 100)
    assert store.validations.latest(other.id) is None
    assert store.validations.list(other.id) == []


def test_previous_controller_set(store: Store) -> None:
    first = store.controller_sets.add(regions=_regions(), provenance={})
    second = store.controller_sets.add(regions=_regions(), provenance={})
    assert store.controller_sets.previous(first.id) is None
    prev = store.controller_sets.previous(second.id)
    assert prev is not None and prev.id == first.id


def test_migration_0003_copies_the_legacy_slot(store_url: str) -> None:
    store = open_store(store_url)
    job = store.jobs.create("validate", {}, None)
    legacy = {"plant": "wahlstrom", "tracking": {"egr_rms": 0.02}, "job_id": job.id, "t": [0.0]}
    cs = store.controller_sets.add(regions=_regions(), provenance={})
    store.controller_sets.set_validation(cs.id, legacy)
    bare = store.controller_sets.add(regions=_regions(), provenance={})
    store.close()
    engine = create_store_engine(store_url)
    migrate(engine, "0002", downgrade=True)
    with engine.connect() as conn:
        tables = conn.execute(text("SELECT COUNT(*) FROM controller_sets")).scalar()
    assert tables == 2
    migrate(engine, "head")
    engine.dispose()
    reopened = open_store(store_url)
    [copied] = reopened.validations.list(cs.id, with_series=True)
    assert copied.plants == ["wahlstrom"] and copied.job_id == job.id
    assert copied.summary["legacy"] is True and copied.summary["verdict"] is None
    assert copied.summary["per_plant"]["wahlstrom"]["eudc"]["tuned"] == {"egr_rms": 0.02}
    assert copied.series == {"legacy_cycle": legacy}
    assert reopened.validations.list(bare.id) == []
    assert reopened.controller_sets.get(cs.id).validation == legacy  # the slot still reads
    reopened.close()
