"""``mpctune bench-client``: a simulated test bench serving a refinement session over REST.

It does what a bench's software does (docs/bench-protocol.md): poll the session's
requested runs, run each on :class:`mpctune.refine.benchsim.BenchPlant` (the
higher-fidelity plant with sensor noise and, optionally, parameters offset from the
twin's) and upload the log as JSON, until the session ends.  Each run's noise is seeded by
the bench seed and the run's id, so a re-run uploads the same log (the service answers 200).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Annotated, Any, Protocol

import typer

from mpctune.errors import MpctuneError

if TYPE_CHECKING:
    import httpx

JSON = dict[str, Any]

#: Session statuses after which no run will be requested.
TERMINAL = frozenset({"succeeded", "failed", "cancelled"})
#: The service's API root (mpctune.api.app.API_PREFIX; not imported: no web stack in the CLI).
API_PREFIX = "/api/v1"
#: Longest wait between two retries of one request [s].
MAX_BACKOFF_S = 30.0


class BenchClientError(MpctuneError, RuntimeError):
    """The service could not be reached, or refused what the client must have to go on."""


class Bench(Protocol):
    """What the client needs of a bench (:class:`~mpctune.refine.benchsim.BenchPlant`)."""

    def run(self, request: Mapping[str, Any], *, run_seed: int) -> JSON:
        """The JSON upload body of one run request."""
        ...


def api_base(url: str) -> str:
    """The API root under the service's ``url`` (``http://host:8000`` → ``…/api/v1``)."""
    root = url.rstrip("/")
    return root if root.endswith(API_PREFIX) else root + API_PREFIX


def server_message(response: httpx.Response) -> str:
    """The service's error message (``detail`` of its JSON error body, else the text)."""
    try:
        body = response.json()
    except ValueError:
        return response.text.strip()[:300] or response.reason_phrase
    if isinstance(body, Mapping):
        return str(body.get("detail") or body.get("error") or body)[:300]
    return str(body)[:300]


class BenchClient:
    """The bench loop: poll a session, run its requested runs, upload the logs.

    Parameters
    ----------
    http : httpx.Client
        Rooted at the API (:func:`api_base`) and carrying the bearer token; tests inject
        one on an ``httpx.MockTransport``.
    session_id : int
    bench : Bench
    poll_s : float
        Wait between two polls [s].
    max_runs : int, optional
        Stop after this many runs were answered (stored, already stored or refused).
    retries : int
        Tries of one request on connection errors and 5xx answers.
    backoff_s : float
        First wait between tries [s]; doubled each time up to :data:`MAX_BACKOFF_S`.
    sleep, echo : callable
        ``time.sleep`` and the line printer (injected by tests).
    """

    def __init__(
        self,
        http: httpx.Client,
        session_id: int,
        bench: Bench,
        *,
        poll_s: float = 1.0,
        max_runs: int | None = None,
        retries: int = 5,
        backoff_s: float = 0.5,
        sleep: Callable[[float], None] = time.sleep,
        echo: Callable[[str], None] = print,
    ) -> None:
        if retries < 1:
            raise BenchClientError("retries must be at least 1")
        self.http = http
        self.session_id = int(session_id)
        self.bench = bench
        self.poll_s = float(poll_s)
        self.max_runs = max_runs
        self.retries = int(retries)
        self.backoff_s = float(backoff_s)
        self._sleep = sleep
        self._echo = echo
        #: Ids of the runs answered (never run again in this process).
        self.answered: set[int] = set()

    def _send(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """One request, retried with backoff on connection errors and 5xx answers; the last
        5xx answer is returned, a connection error on the last try raises."""
        import httpx

        for attempt in range(self.retries):
            if attempt:
                self._sleep(min(self.backoff_s * 2 ** (attempt - 1), MAX_BACKOFF_S))
            try:
                response = self.http.request(method, path, **kwargs)
            except httpx.TransportError as exc:
                if attempt == self.retries - 1:
                    raise BenchClientError(f"{method} {path}: {exc!r}") from exc
                continue
            if response.status_code < 500 or attempt == self.retries - 1:
                return response
        raise AssertionError("unreachable")  # pragma: no cover

    def _get_json(self, path: str, **params: Any) -> Any:
        response = self._send("GET", path, params=params or None)
        if response.status_code != 200:
            raise BenchClientError(f"GET {path}: {response.status_code} {server_message(response)}")
        return response.json()

    def session_status(self) -> str:
        """The session's status (``status``, or its job's)."""
        body = self._get_json(f"/refinements/{self.session_id}")
        job = body.get("job") if isinstance(body.get("job"), Mapping) else {}
        return str(body.get("status") or job.get("status") or "")

    def requested_runs(self) -> list[JSON]:
        """The runs the session wants run now, in order."""
        body = self._get_json(f"/refinements/{self.session_id}/runs", status="requested")
        runs = body.get("items", []) if isinstance(body, Mapping) else body
        return [r for r in runs if r.get("status", "requested") == "requested"]

    def upload(self, run: Mapping[str, Any]) -> tuple[bool, str]:
        """Run one request and upload its log: (answered, the answer's text)."""
        run_id = int(run["id"])
        try:
            body = self.bench.run(run, run_seed=run_id)
        except MpctuneError as exc:  # a request this bench cannot run: say so, go on
            return True, f"not run: {exc}"
        path = f"/refinements/{self.session_id}/runs/{run_id}/result"
        try:
            response = self._send("POST", path, json=body)
        except BenchClientError as exc:
            return False, f"upload failed, will retry: {exc}"
        status = response.status_code
        if status in (200, 201):
            stored = "stored" if status == 201 else "already stored"
            tid = response.json().get("trajectory_id")
            return True, f"{status} {stored}" + (f" (trajectory {tid})" if tid else "")
        if status == 409:
            return True, f"409 already uploaded: {server_message(response)}"
        if status >= 500:
            return (
                False,
                f"{status} after {self.retries} tries, will retry: {server_message(response)}",
            )
        return True, f"{status} refused: {server_message(response)}"

    def _done(self) -> bool:
        return self.max_runs is not None and len(self.answered) >= self.max_runs

    def poll_once(self) -> bool:
        """One pass over the requested runs; False once the session has ended."""
        if self.session_status() in TERMINAL:
            return False
        for run in self.requested_runs():
            if self._done():
                break
            if int(run["id"]) in self.answered:
                continue
            answered, text = self.upload(run)
            if answered:
                self.answered.add(int(run["id"]))
            self._echo(
                f"run {run['id']} region {run.get('region')} attempt {run.get('attempt')}: {text}"
            )
        return True

    def serve(self, *, once: bool = False) -> int:
        """Poll until the session ends (or one pass, or ``max_runs``); the runs answered."""
        while self.poll_once() and not once and not self._done():
            self._sleep(self.poll_s)
        return len(self.answered)


def bench_client(
    url: Annotated[str, typer.Option(help="The service, e.g. http://127.0.0.1:8000.")],
    token: Annotated[
        str, typer.Option(envvar="MPCTUNE_TOKEN", help="Bearer token (engineer or admin).")
    ],
    session: Annotated[int, typer.Option(help="The refinement session's id.")],
    bench: Annotated[str, typer.Option(help="The bench's name in the uploads.")] = "benchsim",
    noise_p_kpa: Annotated[float, typer.Option(help="Sensor noise std on p_im, in kPa.")] = 0.5,
    noise_egr: Annotated[
        float, typer.Option(help="Sensor noise std on the EGR rate, a fraction.")
    ] = 0.003,
    parameter_offset: Annotated[
        float, typer.Option(help="Relative offset of the plant's parameters from the twin's.")
    ] = 0.0,
    seed: Annotated[int, typer.Option(help="Seeds the offset and the noise.")] = 0,
    poll_s: Annotated[float, typer.Option(help="Seconds between polls.")] = 1.0,
    once: Annotated[
        bool, typer.Option("--once", help="One pass over the runs, then exit.")
    ] = False,
    max_runs: Annotated[int | None, typer.Option(help="Exit after this many runs.")] = None,
    noisy_feedback: Annotated[
        bool,
        typer.Option(
            "--noisy-feedback", help="Feed the noisy sensors to the MPC (no ECU filtering)."
        ),
    ] = False,
    precondition_s: Annotated[
        float | None,
        typer.Option(
            help="Seconds the MPC holds the start point before the step (default: the request's)."
        ),
    ] = None,
) -> None:
    """Act as a test bench: run a refinement session's requested runs on the simulated
    engine and upload the logs, until the session ends."""
    import httpx

    from mpctune.refine.benchsim import BenchPlant

    try:
        plant = BenchPlant(
            noise_std=(noise_p_kpa * 1e3, noise_egr),
            parameter_offset=parameter_offset,
            seed=seed,
            name=bench,
            noisy_feedback=noisy_feedback,
            precondition_s=precondition_s,
        )
    except MpctuneError as exc:
        raise typer.BadParameter(str(exc)) from None
    headers = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=api_base(url), headers=headers, timeout=60.0) as http:
        client = BenchClient(
            http, session, plant, poll_s=poll_s, max_runs=max_runs, echo=typer.echo
        )
        try:
            n = client.serve(once=once)
        except BenchClientError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=1) from None
    typer.echo(f"{n} run(s) answered", err=True)


def register(app: typer.Typer) -> None:
    """Add ``bench-client`` to the ``mpctune`` app."""
    app.command("bench-client")(bench_client)
