"""Identity and users: ``/me``, ``/users``; and ``/health`` (no auth)."""

from __future__ import annotations

from fastapi import APIRouter

from mpctune.api import schemas, serializers
from mpctune.api.deps import Admin, AnyUser, StoreDep
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.store import Role

router = APIRouter(responses=ERROR_RESPONSES)


@router.get("/health", response_model=schemas.Health, tags=["health"])
def health(store: StoreDep) -> schemas.Health:
    """Liveness and which database backs the service (no auth)."""
    store.ping()
    return schemas.Health(status="ok", database=store.kind)


@router.get("/me", response_model=schemas.Me, tags=["identity"])
def get_me(user: AnyUser) -> schemas.Me:
    """The caller."""
    return serializers.me(user)


@router.get("/users", response_model=list[schemas.Me], tags=["identity"])
def list_users(store: StoreDep, _: Admin) -> list[schemas.Me]:
    """All users (admin)."""
    return [serializers.me(u) for u in store.users.list()]


@router.post("/users", status_code=201, response_model=schemas.UserCreated, tags=["identity"])
def create_user(body: schemas.UserIn, store: StoreDep, _: Admin) -> schemas.UserCreated:
    """Create a user (admin); the token is in this response only."""
    user, token = store.users.create(body.name, Role(body.role))
    return schemas.UserCreated(id=user.id, name=user.name, role=user.role.value, token=token)
