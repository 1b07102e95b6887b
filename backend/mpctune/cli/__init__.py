"""The ``mpctune`` command line.

Each command group lives in its own module under :mod:`mpctune.cli` and exposes
``register(app)``; the heavy imports happen inside the commands, so ``mpctune --help``
stays fast and the numerical core never pulls in the web stack.
"""

from __future__ import annotations

import importlib

import typer

# Modules of this package that add commands; each defines ``register(app: typer.Typer)``.
_COMMAND_MODULES: tuple[str, ...] = (
    "service",
    "users",
    "plant",
    "sim",
    "demo",
    "tuning",
    "bench_client",
)

app = typer.Typer(
    name="mpctune",
    help="Tune switched-LTI MPC for a diesel air path from expert feedback.",
    no_args_is_help=True,
    add_completion=False,
)


@app.callback()
def _root() -> None:
    """mpctune: plant, closed loop, cost models, tuning, service."""


def _register_all() -> None:
    for name in _COMMAND_MODULES:
        module = importlib.import_module(f"mpctune.cli.{name}")
        module.register(app)


_register_all()


def main() -> None:
    """Console entry point."""
    app()
