"""Schemathesis (4.x) over ``/openapi.json`` against a real server: every check, every phase.

The server has tokens (as anywhere off loopback) and schemathesis sends the operator's, which
the OpenAPI document declares as a bearer scheme: ``ignored_auth`` then checks that every route
that says so refuses a request without it. The run has real ids to work on (a live session
with a map, a saved map, a second session and map for the DELETE routes), so the session routes
are exercised beyond their 404s. It must end with zero failures: no 5xx, no undocumented
status or content type, no response outside its schema, no wrong ``Allow`` header, nothing the
schema refuses accepted.

``positive_data_acceptance`` allows 400 and 422 besides the defaults: the schema cannot say
everything a session refuses (a scan whose beam count does not fit the session's laser, a stamp
far ahead of the session's newest, a ``config`` key the engine does not have), and those answers
are documented on each route. Two checks are narrowed to one route each, for reasons outside
the server: ``POST /sessions`` may answer its documented 503 when ``max_sessions`` (8 here, so
that the run reaches it) are live; and ``POST /jobs/upload`` skips ``negative_data_rejection``,
because the "invalid" ``options`` it generates (an empty array) go out as no part at all, which
is the valid default. The examples are bounded and the seed fixed, so that the run takes well
under a minute and a failure replays.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.server_fixtures import (
    mapping_session,
    running_server,
)

MAX_EXAMPLES = 25
SEED = 20261218
RUN_TIMEOUT_S = 240
ACCEPTED_STATUSES = [200, 201, 204, 400, 401, 403, 404, 409, 422, 429, 503]


OPERATOR = "st-operator-token"
TOKENS = {"operator_tokens": [OPERATOR], "viewer_tokens": ["st-viewer-token"]}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    data = tmp_path_factory.mktemp("schemathesis")
    with running_server(data, token=OPERATOR, max_sessions=8, **TOKENS) as running:
        yield running


def _config(session_id: str, doomed_session: str, map_id: str, doomed_map: str) -> str:
    statuses = ", ".join(str(status) for status in ACCEPTED_STATUSES)
    return f"""
headers = {{ Authorization = "Bearer {OPERATOR}" }}

[checks]
enabled = true  # every check (what `--checks all` does, but the operations below may narrow)
positive_data_acceptance.expected-statuses = [{statuses}]

[parameters]
session_id = "{session_id}"
map_id = "{map_id}"

[[operations]]
include-method = "DELETE"
include-path = "/api/v1/sessions/{{session_id}}"
parameters = {{ session_id = "{doomed_session}" }}

[[operations]]
include-method = "DELETE"
include-path = "/api/v1/maps/{{map_id}}"
parameters = {{ map_id = "{doomed_map}" }}

[[operations]]
include-method = "POST"
include-path = "/api/v1/sessions"
checks.not_a_server_error.expected-statuses = ["2xx", "3xx", "4xx", "503"]

[[operations]]
include-method = "POST"
include-path = "/api/v1/jobs/upload"
checks.negative_data_rejection.enabled = false
"""


def test_schemathesis_finds_nothing_with_all_checks(server, tmp_path):
    with server.client() as client:
        session_id = mapping_session(client, "st-robot", 5)
        doomed_session = mapping_session(client, "st-doomed", 5)
        maps = [
            client.post("/api/v1/maps", json={"session_id": session_id, "name": name}).json()["id"]
            for name in ("st-map", "st-doomed-map")
        ]
    config = tmp_path / "schemathesis.toml"
    config.write_text(_config(session_id, doomed_session, *maps))
    command = [
        sys.executable, "-m", "schemathesis.cli", "--config-file", str(config),
        "run", f"{server.url}/openapi.json",
        "--max-examples", str(MAX_EXAMPLES), "--seed", str(SEED), "--workers", "1",
        "--no-color",
    ]  # fmt: skip
    result = subprocess.run(  # in tmp_path: schemathesis keeps its cache in the working folder
        command, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=tmp_path
    )
    report = result.stdout[-12000:] + result.stderr[-2000:]
    assert result.returncode == 0, report
    assert " passed" in report and "failures" not in report.rsplit("SUMMARY", 1)[-1], report
