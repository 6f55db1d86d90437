"""Schema-driven fuzz (schemathesis) against the service's own OpenAPI document, over real HTTP.

The app (no vehicle: ``connect=False``) runs on uvicorn on a loopback port in a thread of its own; the
schema is read from its ``/openapi.json``; every operation gets a bounded number of generated requests,
positive (conforming to the document) and, where the operation takes input, negative, all with the
bearer token. Checked: no 5xx, and every response conforms to the document (status code, content type,
headers, body schema).

Random ids and random scenarios rarely name anything that exists, so half of the positive cases are
steered: path ids set to the plan and the mission made before the run, a plan request's scenario set
to the thesis scenario (its goal, desired time and options stay generated). That is how the deep paths
(planning, the plot, the cost map, exports, scores, a mission start) are reached.
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

schemathesis = pytest.importorskip("schemathesis")
import uvicorn  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402
from schemathesis.specs.openapi.checks import (  # noqa: E402
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from api.app import create_app  # noqa: E402
from gcs.config import RateLimits, ServiceSettings  # noqa: E402
from gcs.mission import MissionRequest  # noqa: E402
from planning.scenario import Scenario  # noqa: E402
from telemetry.recording.store import TelemetryStore, store_path  # noqa: E402

pytestmark = [pytest.mark.timeout(600), pytest.mark.integration]
TOKEN = "fuzz-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
MAX_EXAMPLES = 40  # per operation and mode: the whole run stays well under a minute
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_headers_conformance,
          response_schema_conformance]
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
THESIS = json.loads((SCENARIOS / "thesis_experiment.json").read_text())


@pytest.fixture(scope="module")
def api_url(tmp_path_factory):
    """The app on uvicorn, with one plan and one (ended) mission in it; yields (base URL, known ids)."""
    data_dir = tmp_path_factory.mktemp("data")
    with TelemetryStore(store_path(data_dir)) as store:  # a mission an earlier run flew and ended
        mission_id = store.create_mission(MissionRequest(Scenario.model_validate(THESIS)).store_entry())
        store.end_mission(mission_id, "aborted", "preflight: the vehicle is not connected")
    # the rate limits lifted: the fuzzer's hundreds of requests per route would be answered 429 (tested apart)
    lifted = RateLimits(plans_per_minute=1e6, plans_burst=10_000, heavy_per_minute=1e6, heavy_burst=10_000)
    settings_ = ServiceSettings(data_dir=data_dir, scenario=SCENARIOS / "thesis_experiment.json", rate_limits=lifted)
    app = create_app(settings_, api_token=TOKEN, connect=False)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))  # the OS picks
    thread = threading.Thread(target=lambda: asyncio.run(server.serve()), name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.05)
    url = "http://127.0.0.1:%d" % server.servers[0].sockets[0].getsockname()[1]
    plan = httpx.post(f"{url}/api/v1/plans", json={"scenario": THESIS}, headers=AUTH, timeout=30)
    assert plan.status_code == 201, plan.text
    mission = httpx.post(f"{url}/api/v1/missions", json={"plan_id": plan.json()["id"]}, headers=AUTH, timeout=30)
    assert mission.status_code == 422, mission.text  # no mocap: its rigid bodies are missing, refused at once
    yield url, sorted({plan.json()["id"], mission_id})
    server.should_exit = True
    thread.join(20)


def steer(case, steered: bool, known_id: int):
    if not steered:
        return case
    for name in ("plan_id", "mission_id"):
        if case.path_parameters and name in case.path_parameters:
            case.path_parameters[name] = known_id
    body = case.body if isinstance(case.body, dict) else None
    if body is not None and case.operation.label == "POST /api/v1/plans":
        case.body = {**body, "scenario": THESIS}
    elif body is not None and case.operation.label == "POST /api/v1/missions":
        if "plan_id" in body:
            case.body = {**body, "plan_id": known_id}
        elif isinstance(body.get("request"), dict):
            case.body = {**body, "request": {**body["request"], "scenario": THESIS}}
    return case


def fuzz_operation(operation, mode, known_ids: list[int], statuses: Counter) -> None:
    """Up to MAX_EXAMPLES requests of one mode against one operation; raises on a failed check."""
    cases = operation.as_strategy(generation_mode=mode)
    if mode is GenerationMode.POSITIVE:
        cases = st.tuples(cases, st.booleans(), st.sampled_from(known_ids)).map(lambda t: steer(*t))

    @given(case=cases)
    @settings(max_examples=MAX_EXAMPLES, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    def run(case) -> None:
        # The check is the schema, not the latency: a first figure, drawn in the renderer process beside four
        # CPU-bound processes (make test-loaded), once took over 30 s.
        response = case.call_and_validate(headers=AUTH, checks=CHECKS, timeout=120)
        statuses[response.status_code] += 1

    run()


def describe(exc: BaseException) -> str:
    """An exception with every exception grouped in it (a failed check, Hypothesis' flaky report)."""
    if isinstance(exc, BaseExceptionGroup):
        return f"{exc.message} [" + "; ".join(describe(e) for e in exc.exceptions) + "]"
    return f"{type(exc).__name__}: {exc}"


def test_no_operation_answers_5xx_or_outside_its_schema(api_url):
    url, known_ids = api_url
    schema = schemathesis.openapi.from_url(f"{url}/openapi.json")
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 15, [op.label for op in operations]
    failures, seen = [], {}
    for operation in operations:
        takes_input = bool(list(operation.iter_parameters())) or bool(operation.body)
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE) if takes_input else (GenerationMode.POSITIVE,):
            try:
                fuzz_operation(operation, mode, known_ids, seen.setdefault(operation.label, Counter()))
            except (Exception, BaseExceptionGroup) as exc:  # failed checks (grouped): report every operation's
                failures.append(f"{operation.label} ({mode.value}): {describe(exc)}")
    print("\n" + "\n".join(f"{label:<48} {dict(sorted(c.items()))}" for label, c in seen.items()))
    assert not failures, "\n\n".join(failures)
    # the steered cases reached the deep paths
    assert seen["POST /api/v1/plans"][201] > 0 and seen["POST /api/v1/missions"][422] > 0
    assert seen["GET /api/v1/plans/{plan_id}/cost_map"][200] > 0
    assert seen["GET /api/v1/missions/{mission_id}/telemetry"][200] > 0
    assert seen["GET /api/v1/missions/{mission_id}/samples"][200] > 0
    assert seen["POST /api/v1/missions/{mission_id}/stop"][409] > 0
