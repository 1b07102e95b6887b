"""``mpctune user ...``: create (prints the token once), list, rotate (prints the new token),
revoke, disable, enable and role. Every change takes effect at once: a running API drops
its cached tokens within a second (see :class:`mpctune.api.deps.TokenCache`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from mpctune.store import Store, UserRecord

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
    """List users: id, name, role, enabled/disabled, created."""
    from mpctune.settings import get_settings
    from mpctune.store import open_store

    store = open_store(get_settings().database_url)
    try:
        for user in store.users.list():
            state = "disabled" if user.disabled else "enabled"
            typer.echo(
                f"{user.id}\t{user.name}\t{user.role.value}\t{state}\t{user.created_at.isoformat()}"
            )
    finally:
        store.close()


def _change(name: str, change: Callable[[Store, UserRecord], str]) -> None:
    """Apply ``change`` to user ``name``; print its line, or the error and exit 1."""
    from mpctune.errors import MpctuneError
    from mpctune.settings import get_settings
    from mpctune.store import open_store

    store = open_store(get_settings().database_url)
    try:
        found = [u for u in store.users.list() if u.name == name]
        if not found:
            typer.echo(f"error: no user {name!r}", err=True)
            raise typer.Exit(code=1)
        typer.echo(change(store, found[0]))
    except MpctuneError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from None
    finally:
        store.close()


NameArg = Annotated[str, typer.Argument(help="The user's name.")]


@user_app.command("rotate")
def rotate(name: NameArg) -> None:
    """Issue a new token (printed once); the old one stops working at once."""
    _change(name, lambda store, user: store.users.rotate_token(user.id)[1])


@user_app.command("revoke")
def revoke(name: NameArg) -> None:
    """Revoke the user's token (rotate to issue a new one)."""
    _change(
        name, lambda store, user: f"revoked the token of {store.users.revoke_token(user.id).name}"
    )


@user_app.command("disable")
def disable(name: NameArg) -> None:
    """Disable a user: their token is refused (labels and jobs keep their author)."""
    _change(name, lambda store, user: f"disabled {store.users.update(user.id, disabled=True).name}")


@user_app.command("enable")
def enable(name: NameArg) -> None:
    """Re-enable a disabled user."""
    _change(name, lambda store, user: f"enabled {store.users.update(user.id, disabled=False).name}")


@user_app.command("role")
def set_role(
    name: NameArg,
    role: Annotated[str, typer.Argument(help="calibrator, engineer or admin.")],
) -> None:
    """Change a user's role."""
    _change(
        name,
        lambda store, user: f"{name} is now {store.users.update(user.id, role=role).role.value}",
    )


def register(app: typer.Typer) -> None:
    """Add the ``user`` command group to the ``mpctune`` app."""
    app.add_typer(user_app, name="user")
