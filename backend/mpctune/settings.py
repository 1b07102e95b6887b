"""Service settings: one pydantic-settings class read from ``MPCTUNE_*`` variables and ``.env``.

The numerical core never reads settings; the store, the API, the job workers and the CLI do.
Tests override them by building a :class:`Settings` directly or by clearing the
:func:`get_settings` cache after changing the environment.

Examples
--------
>>> s = Settings(database_url="sqlite:///:memory:", port=8080)
>>> s.port
8080
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from mpctune.errors import InvalidInputError

_REPO_ROOT = Path(__file__).resolve().parents[2]

LogLevel = Literal["debug", "info", "warning", "error", "critical"]


class SettingsError(InvalidInputError):
    """The environment or ``.env`` holds a setting that is missing or malformed."""


def _default_frontend_dir() -> Path:
    return _REPO_ROOT / "frontend"


def _default_cache_dir() -> Path:
    return Path.home() / ".cache" / "mpctune"


class Settings(BaseSettings):
    """Everything the service needs to know about its environment.

    Attributes
    ----------
    database_url : str
        SQLAlchemy URL of the application database. ``sqlite:///path`` (the default, a
        file under ``./data``, whose folder the store creates when it first opens it:
        reading settings creates nothing) or ``postgresql+psycopg://user@host:port/db``.
    host, port : str, int
        Address the HTTP server binds to.
    workers : int
        Local worker processes ``mpctune serve`` starts beside the API (0 = none).
    dbos_system_database_url : str or None
        DBOS system database; None lets the job engine derive it from ``database_url``.
    cache_dir : Path
        Cached derived data (the plant's dense feedforward tables), default
        ``~/.cache/mpctune``. The plant reads ``MPCTUNE_CACHE_DIR`` itself;
        :meth:`export_environment` hands it a value that came from ``.env``.
    frontend_dir : Path
        Static frontend served at ``/`` (default: the repository's ``frontend/``).
    max_body_bytes : int
        Largest accepted request body [bytes]; larger requests get 413.
    worker_heartbeat_s : float
        How often each job worker records that it is alive [s].
    worker_stale_s : float
        Silence after which a worker counts as dead and another takes over its pending
        jobs [s]; at least three heartbeats.
    log_level : str
        One of debug, info, warning, error, critical.
    """

    model_config = SettingsConfigDict(
        env_prefix="MPCTUNE_",
        env_file=".env",
        env_file_encoding="utf-8",
        extra="ignore",
    )

    database_url: str = "sqlite:///./data/mpctune.db"
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=1, le=65535)
    workers: int = Field(default=2, ge=0, le=64)
    dbos_system_database_url: str | None = None
    cache_dir: Path = Field(default_factory=_default_cache_dir)
    frontend_dir: Path = Field(default_factory=_default_frontend_dir)
    max_body_bytes: int = Field(default=1_000_000, ge=1024, le=1_000_000_000)
    log_level: LogLevel = "info"
    worker_heartbeat_s: float = Field(default=10.0, gt=0.0, le=3600.0)
    worker_stale_s: float = Field(default=60.0, gt=0.0, le=86400.0)

    @field_validator("database_url")
    @classmethod
    def _known_database(cls, value: str) -> str:
        if not value.startswith(("sqlite://", "postgresql://", "postgresql+psycopg://")):
            raise ValueError(
                f"must start with sqlite://, postgresql:// or postgresql+psycopg:// (got {value!r})"
            )
        return value

    @field_validator("log_level", mode="before")
    @classmethod
    def _lower_level(cls, value: object) -> object:
        return value.lower() if isinstance(value, str) else value

    @model_validator(mode="after")
    def _stale_after_heartbeats(self) -> Settings:
        if self.worker_stale_s < 3 * self.worker_heartbeat_s:
            raise ValueError(
                f"MPCTUNE_WORKER_STALE_S ({self.worker_stale_s:g}) must be at least 3 × "
                f"MPCTUNE_WORKER_HEARTBEAT_S ({self.worker_heartbeat_s:g})"
            )
        return self

    def export_environment(self) -> None:
        """Put the settings the numerical core reads itself (``MPCTUNE_CACHE_DIR``) into
        ``os.environ``, for this process and the workers it starts."""
        os.environ["MPCTUNE_CACHE_DIR"] = str(self.cache_dir.expanduser())

    @property
    def database_kind(self) -> Literal["sqlite", "postgresql"]:
        """``"sqlite"`` or ``"postgresql"``, from :attr:`database_url`."""
        return "sqlite" if self.database_url.startswith("sqlite") else "postgresql"


def sqlite_file_folder(url: str) -> Path | None:
    """Create the folder of a file-backed SQLite URL and return it (None otherwise).

    Called when a store engine is created (:mod:`mpctune.store.database`), never when
    settings are read.

    Parameters
    ----------
    url : str
        A SQLAlchemy database URL.
    """
    prefix = "sqlite:///"
    if not url.startswith(prefix):
        return None
    path = url[len(prefix) :].split("?", 1)[0]
    if path in ("", ":memory:"):
        return None
    folder = Path(path).expanduser().parent
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def load_settings() -> Settings:
    """Read settings from the environment and ``.env``, with readable errors.

    Raises
    ------
    SettingsError
        Naming every malformed ``MPCTUNE_*`` variable and why.
    """
    try:
        return Settings()
    except ValidationError as exc:
        problems = "; ".join(
            f"MPCTUNE_{'_'.join(str(p) for p in err['loc']).upper()}: {err['msg']}"
            if err["loc"]
            else str(err["msg"]).removeprefix("Value error, ")
            for err in exc.errors()
        )
        raise SettingsError(f"invalid settings: {problems}") from None


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings (cached; ``get_settings.cache_clear()`` re-reads them)."""
    return load_settings()
