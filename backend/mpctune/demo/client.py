"""A small synchronous client of the REST API (what the demo and scripts use)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import httpx

from mpctune.errors import MpctuneError

TERMINAL = frozenset({"succeeded", "failed", "cancelled"})


class ApiError(MpctuneError, RuntimeError):
    """The service answered with an error (status and its JSON message are kept)."""

    def __init__(self, status: int, body: str) -> None:
        super().__init__(f"HTTP {status}: {body}")
        self.status = status


class JobFailedError(MpctuneError, RuntimeError):
    """A job ended in ``failed`` or ``cancelled``."""


class ServiceClient:
    """Calls ``/api/v1`` with one bearer token.

    Parameters
    ----------
    base_url : str
        e.g. ``http://127.0.0.1:8000``.
    token : str
        The user's API token.
    """

    def __init__(self, base_url: str, token: str, *, timeout_s: float = 60.0) -> None:
        self._http = httpx.Client(
            base_url=f"{base_url}/api/v1",
            headers={"Authorization": f"Bearer {token}"},
            timeout=timeout_s,
        )

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def _call(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        response = self._http.request(method, path, **kwargs)
        if response.status_code >= 400:
            raise ApiError(response.status_code, response.text)
        return response

    def get(self, path: str, **params: Any) -> Any:
        """GET a JSON document (``None`` for 204)."""
        response = self._call("GET", path, params=params or None)
        return None if response.status_code == 204 else response.json()

    def post(self, path: str, body: dict[str, Any]) -> Any:
        """POST a JSON body and return the JSON answer."""
        return self._call("POST", path, json=body).json()

    def submit(self, kind: str, params: dict[str, Any]) -> int:
        """Queue a job; return its id."""
        return int(self.post("/jobs", {"kind": kind, "params": params})["id"])

    def wait(
        self,
        job_id: int,
        *,
        on_progress: Callable[[float, str], None] | None = None,
        poll_s: float = 0.5,
        timeout_s: float = 3600.0,
    ) -> dict[str, Any]:
        """Poll a job until it ends; return it, or raise if it failed or was cancelled."""
        deadline = time.monotonic() + timeout_s
        while True:
            job: dict[str, Any] = self.get(f"/jobs/{job_id}")
            if on_progress is not None:
                on_progress(float(job["progress"]), str(job["message"]))
            if job["status"] in TERMINAL:
                if job["status"] != "succeeded":
                    raise JobFailedError(f"job {job_id} {job['status']}: {job['error']}")
                return job
            if time.monotonic() > deadline:
                raise JobFailedError(f"job {job_id} still {job['status']} after {timeout_s} s")
            time.sleep(poll_s)
