"""What the browser tests share besides fixtures: the live server's handle, screenshots."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from browser_seeding import SeededUsers

SCREENSHOTS = Path(__file__).resolve().parents[1] / "screenshots"


@dataclass(frozen=True)
class LiveServer:
    """A running ``mpctune serve``: where it listens, its database, who may sign in."""

    base_url: str
    database_url: str
    users: SeededUsers
    log: Path


def screenshot(page: Any, name: str) -> Path:
    """Save a full-page screenshot to tests/screenshots/<name>.png (gitignored)."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path
