"""Users and bearer tokens (stored as sha256 hashes, compared in constant time).

A token is rotated (a new one replaces it), revoked (replaced by one nobody holds) or its
user disabled; each change takes effect at the next lookup and is recorded in the audit
trail, whose newest user event doubles as the *credentials generation* a token cache
compares against (:meth:`UserRepository.credentials_generation`). Users are disabled,
never deleted, so their labels and jobs keep an author.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from mpctune.errors import ConflictError, InvalidInputError, NotFoundError
from mpctune.store.audit import add_event
from mpctune.store.database import Database
from mpctune.store.models import AuditEvent, User
from mpctune.store.records import Role, UserRecord

TOKEN_BYTES = 32


def hash_token(token: str) -> str:
    """Hex sha256 of a token (what the users table stores)."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def _record(row: User) -> UserRecord:
    return UserRecord(
        id=row.id,
        name=row.name,
        role=Role(row.role),
        created_at=row.created_at,
        disabled=bool(row.disabled),
    )


def _role(role: Role | str) -> Role:
    try:
        return Role(role)
    except ValueError:
        raise InvalidInputError(
            f"role: must be one of {[r.value for r in Role]}, got {role!r}"
        ) from None


def _locked(s: Session, user_id: int) -> User:
    row = s.get(User, user_id, with_for_update=True)
    if row is None:
        raise NotFoundError(f"user {user_id} not found")
    return row


def _audit(s: Session, row: User, action: str, by: int | None, **detail: object) -> None:
    add_event(s, actor_id=by, action=action, object_kind="user", object_id=row.id,
              detail={"name": row.name, **detail})  # fmt: skip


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
        role = _role(role)
        name = _valid_name(name)
        token = secrets.token_urlsafe(TOKEN_BYTES)
        with self._db.session() as s:
            if s.scalar(select(User.id).where(User.name == name)) is not None:
                raise ConflictError(f"user {name!r} exists")
            row = User(name=name, role=role.value, token_hash=hash_token(token))
            s.add(row)
            s.flush()
            _audit(s, row, "create", None, role=role.value)
            return _record(row), token

    def by_token(self, token: str) -> UserRecord | None:
        """The user owning ``token``, or None (also for a disabled user)."""
        digest = hash_token(token)
        with self._db.session(write=False) as s:
            row = s.scalar(select(User).where(User.token_hash == digest))
            # The indexed lookup matches on the hash; compare again in constant time so the
            # check itself leaks nothing through timing.
            if row is None or not hmac.compare_digest(row.token_hash, digest) or row.disabled:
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

    def rotate_token(self, user_id: int, *, by: int | None = None) -> tuple[UserRecord, str]:
        """Give the user a new token (returned once); the old one stops working at once."""
        token = secrets.token_urlsafe(TOKEN_BYTES)
        with self._db.session() as s:
            row = _locked(s, user_id)
            row.token_hash = hash_token(token)
            _audit(s, row, "rotate_token", by)
            return _record(row), token

    def revoke_token(self, user_id: int, *, by: int | None = None) -> UserRecord:
        """Invalidate the user's token (nobody learns the replacement; rotate to issue one)."""
        with self._db.session() as s:
            row = _locked(s, user_id)
            row.token_hash = hash_token(secrets.token_urlsafe(TOKEN_BYTES))
            _audit(s, row, "revoke_token", by)
            return _record(row)

    def update(
        self,
        user_id: int,
        *,
        role: Role | str | None = None,
        disabled: bool | None = None,
        by: int | None = None,
    ) -> UserRecord:
        """Change a user's role and/or disable (or re-enable) them.

        Raises
        ------
        ConflictError
            The change would leave no enabled admin (nobody could manage users).
        NotFoundError, InvalidInputError
        """
        new_role = None if role is None else _role(role)
        with self._db.session() as s:
            row = _locked(s, user_id)
            before = (row.role, bool(row.disabled))
            if new_role is not None:
                row.role = new_role.value
            if disabled is not None:
                row.disabled = disabled
            after = (row.role, bool(row.disabled))
            if after == before:
                return _record(row)
            if before == (Role.ADMIN.value, False) and after != before:
                others = s.scalar(
                    select(func.count(User.id)).where(
                        User.role == Role.ADMIN.value, User.disabled.is_(False), User.id != row.id
                    )
                )
                if not others:
                    raise ConflictError(f"user {row.name!r} is the last enabled admin")
            _audit(s, row, "update", by, role=[before[0], after[0]],
                   disabled=[before[1], after[1]])  # fmt: skip
            return _record(row)

    def credentials_generation(self) -> int:
        """Id of the newest change to any user's credentials or access (0 if none).

        It grows with every create, rotate, revoke, role change and disable, so a cache
        of token lookups that remembers it knows when to drop its entries.
        """
        query = select(func.max(AuditEvent.id)).where(AuditEvent.object_kind == "user")
        with self._db.session(write=False) as s:
            return int(s.scalar(query) or 0)

    def names(self) -> dict[int, str]:
        """Map user id → name."""
        return {u.id: u.name for u in self.list()}
