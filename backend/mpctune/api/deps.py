"""Typed dependencies: the store, the settings and the authenticated user with a role."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from mpctune.api.errors import ApiError
from mpctune.settings import Settings
from mpctune.store import Role, Store, UserRecord

bearer = HTTPBearer(auto_error=False, description="API token from `mpctune user create`.")


def get_store(request: Request) -> Store:
    """The store the app was created with."""
    store: Store = request.app.state.store
    return store


def get_settings_dep(request: Request) -> Settings:
    """The settings the app was created with."""
    settings: Settings = request.app.state.settings
    return settings


StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]


def require(role: Role) -> Callable[[Store, HTTPAuthorizationCredentials | None], UserRecord]:
    """A dependency returning the caller, who must hold ``role`` or a higher one.

    Missing or unknown token → 401; insufficient role → 403. The returned function carries
    ``required_role`` so tests can read each route's requirement.
    """

    def current_user(store: StoreDep, credentials: Credentials) -> UserRecord:
        if credentials is None or not credentials.credentials:
            raise ApiError(401, "missing bearer token", headers={"WWW-Authenticate": "Bearer"})
        user = store.users.by_token(credentials.credentials)
        if user is None:
            raise ApiError(401, "invalid token", headers={"WWW-Authenticate": "Bearer"})
        if not user.role.allows(role):
            raise ApiError(403, f"needs role {role.value} or higher (you are {user.role.value})")
        return user

    current_user.required_role = role  # type: ignore[attr-defined]
    return current_user


AnyUser = Annotated[UserRecord, Depends(require(Role.CALIBRATOR))]
Engineer = Annotated[UserRecord, Depends(require(Role.ENGINEER))]
Admin = Annotated[UserRecord, Depends(require(Role.ADMIN))]
