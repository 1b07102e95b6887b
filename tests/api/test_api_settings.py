"""Settings: MPCTUNE_* variables, .env, validation with readable errors, the cached getter."""

from __future__ import annotations

from pathlib import Path

import pytest

from mpctune.settings import Settings, SettingsError, get_settings, load_settings


def test_environment_overrides_defaults(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPCTUNE_PORT", "8123")
    monkeypatch.setenv("MPCTUNE_DATABASE_URL", f"sqlite:///{tmp_path}/nested/app.db")
    monkeypatch.setenv("MPCTUNE_LOG_LEVEL", "DEBUG")
    settings = load_settings()
    assert settings.port == 8123 and settings.log_level == "debug"
    assert settings.database_kind == "sqlite"
    assert not (tmp_path / "nested").exists()  # reading settings creates nothing


def test_dotenv_file_is_read(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / ".env").write_text("MPCTUNE_WORKERS=5\nMPCTUNE_MAX_BODY_BYTES=4096\n")
    settings = load_settings()
    assert (settings.workers, settings.max_body_bytes) == (5, 4096)


def test_invalid_values_name_the_variable(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPCTUNE_PORT", "99999")
    monkeypatch.setenv("MPCTUNE_DATABASE_URL", "mysql://x")
    with pytest.raises(SettingsError) as info:
        load_settings()
    message = str(info.value)
    assert "MPCTUNE_PORT" in message and "MPCTUNE_DATABASE_URL" in message


def test_getter_is_cached(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    get_settings.cache_clear()
    try:
        monkeypatch.setenv("MPCTUNE_PORT", "8001")
        first = get_settings()
        monkeypatch.setenv("MPCTUNE_PORT", "8002")
        assert get_settings() is first and first.port == 8001
        get_settings.cache_clear()
        assert get_settings().port == 8002
    finally:
        get_settings.cache_clear()


def test_postgres_url_kind() -> None:
    settings = Settings(database_url="postgresql+psycopg://u@h:5432/db")
    assert settings.database_kind == "postgresql"


def test_cache_dir_from_dotenv_reaches_the_plant(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from mpctune.plant.ffmap import cache_dir

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MPCTUNE_CACHE_DIR", raising=False)
    assert load_settings().cache_dir == cache_dir() == Path.home() / ".cache" / "mpctune"
    (tmp_path / ".env").write_text(f"MPCTUNE_CACHE_DIR={tmp_path / 'tables'}\n")
    settings = load_settings()
    assert cache_dir() != settings.cache_dir  # .env is the settings' alone ...
    settings.export_environment()  # ... until serve / worker export it
    assert cache_dir() == tmp_path / "tables"


def test_stale_time_must_cover_three_heartbeats(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPCTUNE_WORKER_HEARTBEAT_S", "10")
    monkeypatch.setenv("MPCTUNE_WORKER_STALE_S", "20")
    with pytest.raises(SettingsError, match="MPCTUNE_WORKER_STALE_S"):
        load_settings()
    monkeypatch.setenv("MPCTUNE_WORKER_STALE_S", "30")
    assert load_settings().worker_stale_s == 30.0
