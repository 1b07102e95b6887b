"""Identity and users: ``/me``, ``/users``; and ``/health`` (no auth)."""

from __future__ import annotations

from fastapi import APIRouter, Response

from mpctune.api import schemas, serializers
from mpctune.api.deps import Admin, AnyUser, PathId, StoreDep, TokenCacheDep
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.store import Role, UserRecord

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


def _user_out(user: UserRecord) -> schemas.UserOut:
    return schemas.UserOut(
        id=user.id,
        name=user.name,
        role=user.role.value,
        disabled=user.disabled,
        created_at=user.created_at,
    )


@router.get("/users", response_model=list[schemas.UserOut], tags=["identity"])
def list_users(store: StoreDep, _: Admin) -> list[schemas.UserOut]:
    """All users (admin), disabled ones included."""
    return [_user_out(u) for u in store.users.list()]


@router.post("/users", status_code=201, response_model=schemas.UserCreated, tags=["identity"])
def create_user(body: schemas.UserIn, store: StoreDep, _: Admin) -> schemas.UserCreated:
    """Create a user (admin); the token is in this response only."""
    user, token = store.users.create(body.name, Role(body.role))
    return schemas.UserCreated(id=user.id, name=user.name, role=user.role.value, token=token)


@router.patch("/users/{user_id}", response_model=schemas.UserOut, tags=["identity"])
def update_user(
    user_id: PathId, body: schemas.UserPatch, store: StoreDep, cache: TokenCacheDep, admin: Admin
) -> schemas.UserOut:
    """Change a user's role or disable / re-enable them (admin); effective at once.

    409 if it would leave no enabled admin.
    """
    user = store.users.update(user_id, role=body.role, disabled=body.disabled, by=admin.id)
    cache.invalidate()
    return _user_out(user)


@router.post("/users/{user_id}/token", response_model=schemas.UserCreated, tags=["identity"])
def rotate_token(
    user_id: PathId, store: StoreDep, cache: TokenCacheDep, admin: Admin
) -> schemas.UserCreated:
    """Issue the user a new token (shown only in this response); the old one stops working."""
    user, token = store.users.rotate_token(user_id, by=admin.id)
    cache.invalidate()
    return schemas.UserCreated(id=user.id, name=user.name, role=user.role.value, token=token)


@router.delete(
    "/users/{user_id}/token", status_code=204, response_class=Response, tags=["identity"]
)
def revoke_token(user_id: PathId, store: StoreDep, cache: TokenCacheDep, admin: Admin) -> Response:
    """Revoke the user's token at once (admin); rotate to issue a new one."""
    store.users.revoke_token(user_id, by=admin.id)
    cache.invalidate()
    return Response(status_code=204)
