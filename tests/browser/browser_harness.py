"""What the browser tests share besides fixtures: the live server's handle, screenshots."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from browser_seeding import SeededUsers

SCREENSHOTS = Path(__file__).resolve().parents[1] / "screenshots"
AXE = Path(__file__).resolve().parents[2] / "build" / "node" / "node_modules" / "axe-core"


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


def serious_axe_violations(page: Any) -> list[str]:
    """axe-core (npm, installed by ``make axe``) run on the page as it is: its serious and
    critical violations as ``"<rule>: <n> × <first target>"``."""
    script = AXE / "axe.min.js"
    assert script.exists(), f"{script} missing: run `make axe` (npm install axe-core)"
    page.add_script_tag(path=str(script))
    found: list[str] = page.evaluate(
        "async () => (await axe.run(document, { resultTypes: ['violations'] })).violations"
        ".filter((v) => ['serious', 'critical'].includes(v.impact))"
        ".map((v) => `${v.id}: ${v.nodes.length} × ${v.nodes[0].target.join(' ')}`)"
    )
    return found
