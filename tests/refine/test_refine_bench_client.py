"""The bench client against a fake refinement service (an ``httpx.MockTransport``): it runs
the requested runs, uploads each once, retries after 503s and connection errors, goes on
after 409/422, and stops when the session ends."""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest
from typer.testing import CliRunner

from mpctune.cli import app
from mpctune.cli.bench_client import BenchClient, BenchClientError, api_base
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.refine.benchsim import BenchPlant
from mpctune.refine.requests import run_request_controller

SESSION = 5


def _run(run_id: int, region: int, attempt: int = 1) -> dict[str, Any]:
    body = run_request_controller(default_regions()[region], Weights.default())
    return {"id": run_id, "session_id": SESSION, "attempt": attempt, "status": "requested", **body}


class FakeService:
    """Just enough of docs/bench-protocol.md: the session ends once every run has a result.

    ``answers`` scripts the first answers of an upload (status codes or an exception),
    ``get_failures`` the first answers of the session GET.
    """

    def __init__(self, runs: list[dict[str, Any]]) -> None:
        self.runs = {r["id"]: r for r in runs}
        self.answers: dict[int, list[int | Exception]] = {}
        self.get_failures: list[int | Exception] = []
        self.uploads: dict[int, list[dict[str, Any]]] = {r["id"]: [] for r in runs}
        self.stored: dict[int, dict[str, Any]] = {}
        self.tokens: set[str] = set()
        self.status = "running"

    def handler(self, request: httpx.Request) -> httpx.Response:
        self.tokens.add(request.headers.get("authorization", ""))
        path = request.url.path.removeprefix("/api/v1")
        if path == f"/refinements/{SESSION}":
            return self._session()
        if path == f"/refinements/{SESSION}/runs":
            assert request.url.params["status"] == "requested"
            runs = [r for r in self.runs.values() if r["status"] == "requested"]
            return httpx.Response(200, json=runs)
        parts = path.split("/")
        if request.method == "POST" and parts[-1] == "result":
            return self._upload(int(parts[-2]), json.loads(request.content))
        return httpx.Response(404, json={"error": "not_found", "detail": path})

    def _session(self) -> httpx.Response:
        if self.get_failures:
            failure = self.get_failures.pop(0)
            if isinstance(failure, Exception):
                raise failure
            return httpx.Response(failure, json={"detail": "busy"})
        if all(r["status"] != "requested" for r in self.runs.values()):
            self.status = "succeeded"
        return httpx.Response(200, json={"job": {"id": SESSION, "status": self.status}})

    def _upload(self, run_id: int, body: dict[str, Any]) -> httpx.Response:
        self.uploads[run_id].append(body)
        script = self.answers.get(run_id, [])
        if script:
            answer = script.pop(0)
            if isinstance(answer, Exception):
                raise answer
            if answer != 201:
                self.runs[run_id]["status"] = "withdrawn" if answer < 500 else "requested"
                return httpx.Response(answer, json={"error": "x", "detail": f"said {answer}"})
        created = run_id not in self.stored
        self.stored[run_id] = body
        self.runs[run_id]["status"] = "uploaded"
        return httpx.Response(201 if created else 200, json={"trajectory_id": 100 + run_id})


class Recorder:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.sleeps: list[float] = []

    def echo(self, line: str) -> None:
        self.lines.append(line)

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)


def _client(service: FakeService, rec: Recorder, **kwargs: Any) -> BenchClient:
    http = httpx.Client(
        transport=httpx.MockTransport(service.handler), base_url="http://bench.test/api/v1"
    )
    bench = BenchPlant(noise_std=(500.0, 0.003), seed=1, name="cell-sim")
    return BenchClient(
        http, SESSION, bench, poll_s=0.25, backoff_s=0.1, sleep=rec.sleep, echo=rec.echo, **kwargs
    )


@pytest.fixture(scope="module")
def runs() -> list[dict[str, Any]]:
    return [_run(1, 5), _run(2, 0, attempt=2)]


def test_uploads_each_run_once_retries_a_503_and_stops(runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs)))
    service.answers[2] = [503, 503]
    rec = Recorder()
    assert _client(service, rec).serve() == 2
    assert [len(service.uploads[i]) for i in (1, 2)] == [1, 3]  # 2 × 503, then stored
    assert service.stored[2] == service.uploads[2][0]  # the retry sent the same log
    assert rec.sleeps[:2] == [0.1, 0.2]  # backoff doubles
    assert rec.lines == [
        "run 1 region 5 attempt 1: 201 stored (trajectory 101)",
        "run 2 region 0 attempt 2: 201 stored (trajectory 102)",
    ]
    body = service.stored[1]
    assert body["bench"] == "cell-sim" and body["units"]["p_im"] == "kPa"
    assert len(body["signals"]["p_im"]) == 501 and body["noise_std"]["egr_rate"] == 0.3
    # The noise is seeded by the run's id: this is the log BenchPlant gives for run 1.
    expected = BenchPlant(noise_std=(500.0, 0.003), seed=1, name="cell-sim").run(
        runs[0], run_seed=1
    )
    assert body == json.loads(json.dumps(expected))


def test_conflict_and_refusal_are_logged_and_passed(runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs)))
    service.answers = {1: [409], 2: [422]}
    rec = Recorder()
    assert _client(service, rec).serve() == 2
    assert [len(service.uploads[i]) for i in (1, 2)] == [1, 1]  # neither is sent again
    assert rec.lines[0].endswith("409 already uploaded: said 409")
    assert rec.lines[1].endswith("422 refused: said 422")


def test_connection_errors_are_retried(runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs[:1])))
    service.get_failures = [httpx.ConnectError("refused"), 502]
    service.answers[1] = [httpx.ReadTimeout("slow")]
    rec = Recorder()
    assert _client(service, rec).serve() == 1
    assert len(service.uploads[1]) == 2 and 1 in service.stored


def test_a_service_that_stays_down_ends_the_client(runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs[:1])))
    service.get_failures = [httpx.ConnectError("refused")] * 3
    with pytest.raises(BenchClientError, match="refused"):
        _client(service, Recorder(), retries=3).serve()


def test_upload_that_keeps_failing_is_tried_again_next_poll(runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs[:1])))
    service.answers[1] = [503, 503]
    rec = Recorder()
    assert _client(service, rec, retries=2).serve() == 1
    assert "503 after 2 tries, will retry" in rec.lines[0]
    assert rec.lines[1].endswith("201 stored (trajectory 101)")
    assert 0.25 in rec.sleeps  # the poll interval between the two passes


def test_once_and_max_runs_stop_early(runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs)))
    assert _client(service, Recorder(), max_runs=1).serve() == 1
    assert [len(service.uploads[i]) for i in (1, 2)] == [1, 0]
    service.answers[2] = [503]
    assert _client(service, Recorder(), retries=1).serve(once=True) == 0
    assert service.status == "running"


def test_a_terminal_session_is_not_served(runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs)))
    service.status = "cancelled"
    for run in service.runs.values():
        run["status"] = "withdrawn"
    assert _client(service, Recorder()).serve() == 0
    assert not any(service.uploads.values())


def test_a_request_the_bench_cannot_run_is_reported(runs: list[dict[str, Any]]) -> None:
    bad = json.loads(json.dumps(runs[0]))
    bad["controller"]["horizon"] = 0
    service = FakeService([bad])
    rec = Recorder()
    assert _client(service, rec, max_runs=1).serve() == 1
    assert "not run" in rec.lines[0] and "controller.horizon" in rec.lines[0]
    assert not service.uploads[1]


def test_api_base() -> None:
    assert api_base("http://h:8000/") == "http://h:8000/api/v1"
    assert api_base("http://h:8000/api/v1") == "http://h:8000/api/v1"


def test_cli_serves_a_session(monkeypatch: pytest.MonkeyPatch, runs: list[dict[str, Any]]) -> None:
    service = FakeService(json.loads(json.dumps(runs[:1])))
    real = httpx.Client

    def client(**kwargs: Any) -> httpx.Client:
        assert kwargs["base_url"] == "http://svc:8000/api/v1"
        return real(transport=httpx.MockTransport(service.handler), **kwargs)

    monkeypatch.setattr(httpx, "Client", client)
    args = ["bench-client", "--url", "http://svc:8000", "--token", "tok", "--session", "5",
            "--bench", "cell-9", "--noise-p-kpa", "0.2", "--poll-s", "0"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "run 1 region 5 attempt 1: 201 stored (trajectory 101)" in result.output
    assert service.tokens == {"Bearer tok"}
    assert service.stored[1]["bench"] == "cell-9"
    assert service.stored[1]["noise_std"]["p_im"] == pytest.approx(0.2)


def test_cli_refuses_bad_settings() -> None:
    args = ["bench-client", "--url", "http://svc", "--token", "t", "--session", "1",
            "--parameter-offset", "0.9"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code != 0
    assert "parameter_offset" in result.output
