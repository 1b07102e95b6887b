"""Users and bearer tokens (stored as sha256 hashes, compared in constant time)."""

from __future__ import annotations

import hashlib
import hmac
import secrets

from sqlalchemy import select

from mpctune.errors import ConflictError, InvalidInputError, NotFoundError
from mpctune.store.database import Database
from mpctune.store.models import User
from mpctune.store.records import Role, UserRecord

TOKEN_BYTES = 32


def hash_token(token: str) -> str:
    """Hex sha256 of a token (what the users table stores)."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def _record(row: User) -> UserRecord:
    return UserRecord(id=row.id, name=row.name, role=Role(row.role), created_at=row.created_at)


def _valid_name(name: str) -> str:
    stripped = name.strip()
    if not 1 <= len(stripped) <= 64:
        raise InvalidInputError("name: must be 1 to 64 characters")
    return stripped


class UserRepository:
    """Users with roles calibrator / engineer / admin."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def create(self, name: str, role: Role | str) -> tuple[UserRecord, str]:
        """Create a user; return it and its token (shown once, only its hash is stored).

        Raises
        ------
        ConflictError
            The name is taken.
        InvalidInputError
            Unknown role or empty name.
        """
        try:
            role = Role(role)
        except ValueError:
            raise InvalidInputError(
                f"role: must be one of {[r.value for r in Role]}, got {role!r}"
            ) from None
        name = _valid_name(name)
        token = secrets.token_urlsafe(TOKEN_BYTES)
        with self._db.session() as s:
            if s.scalar(select(User.id).where(User.name == name)) is not None:
                raise ConflictError(f"user {name!r} exists")
            row = User(name=name, role=role.value, token_hash=hash_token(token))
            s.add(row)
            s.flush()
            return _record(row), token

    def by_token(self, token: str) -> UserRecord | None:
        """The user owning ``token``, or None."""
        digest = hash_token(token)
        with self._db.session(write=False) as s:
            row = s.scalar(select(User).where(User.token_hash == digest))
            # The indexed lookup matches on the hash; compare again in constant time so the
            # check itself leaks nothing through timing.
            if row is None or not hmac.compare_digest(row.token_hash, digest):
                return None
            return _record(row)

    def get(self, user_id: int) -> UserRecord:
        """The user with this id (NotFoundError otherwise)."""
        with self._db.session(write=False) as s:
            row = s.get(User, user_id)
            if row is None:
                raise NotFoundError(f"user {user_id} not found")
            return _record(row)

    def list(self) -> list[UserRecord]:
        """All users by id."""
        with self._db.session(write=False) as s:
            return [_record(r) for r in s.scalars(select(User).order_by(User.id))]

    def names(self) -> dict[int, str]:
        """Map user id → name."""
        return {u.id: u.name for u in self.list()}
