"""The REST API (docs/api.md): :func:`create_app` serves ``/api/v1``, ``/docs`` and the frontend."""

from mpctune.api.app import API_PREFIX, create_app

__all__ = ["API_PREFIX", "create_app"]
