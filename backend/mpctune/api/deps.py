"""Typed dependencies: the store, the settings and the authenticated user with a role."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from mpctune.api.errors import ApiError
from mpctune.api.schemas import MAX_ID
from mpctune.settings import Settings
from mpctune.store import Role, Store, UserRecord
from mpctune.store.users import hash_token

bearer = HTTPBearer(auto_error=False, description="API token from `mpctune user create`.")


def get_store(request: Request) -> Store:
    """The store the app was created with."""
    store: Store = request.app.state.store
    return store


def get_settings_dep(request: Request) -> Settings:
    """The settings the app was created with."""
    settings: Settings = request.app.state.settings
    return settings


#: A path id: 1..MAX_ID (out of range is a 422 naming the parameter).
PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]


class TokenCache:
    """Recently seen tokens → users, for ``ttl_s`` seconds (saves a query per request).

    Keys are the tokens' sha256 digests, never the tokens. Revocation is not delayed by
    the cache: changes made through this process's API clear it (:meth:`invalidate`),
    and at most every ``generation_check_s`` a lookup compares the store's credentials
    generation (one indexed query) and drops every entry when any user's token, role or
    access changed — so a change made by another process (``mpctune user ...``, another
    API replica) takes effect within ``generation_check_s``.
    """

    def __init__(
        self, ttl_s: float = 30.0, max_entries: int = 4096, generation_check_s: float = 1.0
    ) -> None:
        self.ttl_s = ttl_s
        self.max_entries = max_entries
        self.generation_check_s = generation_check_s
        self._entries: dict[str, tuple[float, UserRecord]] = {}
        self._lock = threading.Lock()
        self._generation: int | None = None
        self._checked_at = -float("inf")

    def invalidate(self) -> None:
        """Forget every cached token (a user's credentials or access changed)."""
        with self._lock:
            self._entries.clear()
            self._checked_at = -float("inf")

    def _revalidate(self, store: Store, now: float) -> None:
        with self._lock:
            if now - self._checked_at < self.generation_check_s:
                return
            self._checked_at = now
        generation = store.users.credentials_generation()
        with self._lock:
            if generation != self._generation:
                self._entries.clear()
                self._generation = generation

    def user(self, store: Store, token: str) -> UserRecord | None:
        """The token's user (cached), or None for an unknown token (not cached)."""
        digest = hash_token(token)
        now = time.monotonic()
        self._revalidate(store, now)
        with self._lock:
            hit = self._entries.get(digest)
        if hit is not None and now - hit[0] < self.ttl_s:
            return hit[1]
        user = store.users.by_token(token)
        if user is not None:
            with self._lock:
                if len(self._entries) >= self.max_entries:
                    self._entries.clear()
                self._entries[digest] = (now, user)
        return user


def _token_cache(request: Request) -> TokenCache:
    cache: TokenCache = request.app.state.token_cache
    return cache


TokenCacheDep = Annotated[TokenCache, Depends(_token_cache)]


def require(
    role: Role,
) -> Callable[[Store, TokenCache, HTTPAuthorizationCredentials | None], UserRecord]:
    """A dependency returning the caller, who must hold ``role`` or a higher one.

    Missing or unknown token → 401; insufficient role → 403. The returned function carries
    ``required_role`` so tests can read each route's requirement.
    """

    def current_user(store: StoreDep, cache: TokenCacheDep, credentials: Credentials) -> UserRecord:
        if credentials is None or not credentials.credentials:
            raise ApiError(401, "missing bearer token", headers={"WWW-Authenticate": "Bearer"})
        user = cache.user(store, credentials.credentials)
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
