"""Property test against the OpenAPI spec: bodies generated from each POST route's JSON schema
(valid ones and broken ones) never get a 5xx, and the session keeps running."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.server_fixtures import FAST_CONFIG, LASER, running_server

MAX_ITEMS = 4
FINITE = st.floats(allow_nan=False, allow_infinity=False)  # JSON cannot carry inf or NaN
ANY_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | FINITE | st.text(max_size=6),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


def strategy_for(schema: dict, spec: dict, depth: int = 0) -> st.SearchStrategy:
    """A hypothesis strategy for JSON values matching an OpenAPI (JSON Schema) ``schema``."""
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[1]
        return strategy_for(spec["components"]["schemas"][name], spec, depth + 1)
    for key in ("anyOf", "oneOf"):
        if key in schema:
            return st.one_of([strategy_for(s, spec, depth + 1) for s in schema[key]])
    if "const" in schema:
        return st.just(schema["const"])
    if "enum" in schema:
        return st.sampled_from(schema["enum"])
    kind = schema.get("type")
    if kind == "object" and depth < 6:
        properties = schema.get("properties", {})
        required = set(schema.get("required", ()))
        return st.fixed_dictionaries(
            {k: strategy_for(v, spec, depth + 1) for k, v in properties.items() if k in required},
            optional={
                k: strategy_for(v, spec, depth + 1)
                for k, v in properties.items()
                if k not in required
            },
        )
    if kind == "array":
        low = min(schema.get("minItems", 0), MAX_ITEMS)
        return st.lists(strategy_for(schema.get("items", {}), spec, depth + 1), min_size=low,
                        max_size=max(low, MAX_ITEMS))  # fmt: skip
    if kind == "number":
        return st.floats(schema.get("minimum", schema.get("exclusiveMinimum")),
                         schema.get("maximum"), allow_nan=False, allow_infinity=False)  # fmt: skip
    if kind == "integer":
        low = int(schema.get("minimum", -(2**31)))
        return st.integers(low, int(min(schema.get("maximum", 2**31), low + 50)))
    if kind == "string":
        if "pattern" in schema:
            return st.from_regex(schema["pattern"], fullmatch=True)
        return st.text(
            max_size=schema.get("maxLength", 12) if schema.get("maxLength", 99) < 12 else 12
        )
    if kind == "boolean":
        return st.booleans()
    if kind == "null":
        return st.none()
    return ANY_JSON


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("fuzz"), max_sessions=8) as running:
        yield running


@pytest.fixture(scope="module")
def client(server):
    with server.client() as http:
        yield http


@pytest.fixture(scope="module")
def session_id(client):
    body = {"robot_id": "fuzz-robot", "laser": LASER, "config": FAST_CONFIG}
    return client.post("/api/v1/sessions", json=body).json()["id"]


@pytest.fixture(scope="module")
def operations(client):
    spec = client.get("/openapi.json").json()
    found = []
    for path, methods in spec["paths"].items():
        post = methods.get("post", {})
        content = post.get("requestBody", {}).get("content", {})
        if "application/json" in content:
            found.append((path, strategy_for(content["application/json"]["schema"], spec)))
    assert len(found) >= 6, [p for p, _ in found]
    return found


def _mutate(body, junk):
    if isinstance(body, dict) and body and junk is not None:
        key = sorted(body)[0]
        return {**body, key: junk}
    return body


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_bodies_from_the_openapi_schemas_never_get_a_5xx(client, session_id, operations, data):
    path, strategy = data.draw(st.sampled_from(operations), label="route")
    body = data.draw(strategy, label="body")
    body = _mutate(body, data.draw(st.none() | ANY_JSON, label="junk"))
    url = path.replace("{session_id}", session_id).replace("{job_id}", "0" * 12)
    response = client.post(url, json=body)
    assert response.status_code < 500, (url, body, response.text)
    if path == "/api/v1/sessions" and response.status_code == 201:
        client.delete(f"/api/v1/sessions/{response.json()['id']}")
    assert client.get(f"/api/v1/sessions/{session_id}").json()["status"] == "running"
