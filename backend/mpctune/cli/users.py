"""``mpctune user create NAME --role R`` (prints the token once) and ``mpctune user list``."""

from __future__ import annotations

from typing import Annotated

import typer

user_app = typer.Typer(help="Manage users and their API tokens.", no_args_is_help=True)


@user_app.command("create")
def create(
    name: Annotated[str, typer.Argument(help="Unique user name.")],
    role: Annotated[
        str, typer.Option("--role", "-r", help="calibrator, engineer or admin.")
    ] = "calibrator",
) -> None:
    """Create a user and print their bearer token (shown only this once)."""
    from mpctune.errors import MpctuneError
    from mpctune.settings import get_settings
    from mpctune.store import open_store

    store = open_store(get_settings().database_url)
    try:
        user, token = store.users.create(name, role)
    except MpctuneError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from None
    finally:
        store.close()
    typer.echo(f"created user {user.name} (id {user.id}, role {user.role.value})", err=True)
    typer.echo(token)


@user_app.command("list")
def list_users() -> None:
    """List users: id, name, role, created."""
    from mpctune.settings import get_settings
    from mpctune.store import open_store

    store = open_store(get_settings().database_url)
    try:
        for user in store.users.list():
            typer.echo(f"{user.id}\t{user.name}\t{user.role.value}\t{user.created_at.isoformat()}")
    finally:
        store.close()


def register(app: typer.Typer) -> None:
    """Add the ``user`` command group to the ``mpctune`` app."""
    app.add_typer(user_app, name="user")
