"""protocol/openapi.yaml against a live server: schemathesis-generated requests, then hand-made ones.

The server runs in its own subprocess (small limits, so hand-made requests can
reach them, plus the test-only envs of tests/plugins). Generated env and
instance ids are mostly unknown, so dm_control stays out of generation (apart
from the documented examples); generated requests also run on real instances:
every instance route but DELETE on a CartPole instance, and step, reset,
render and q_star on a RobotGridWorld one, step and reset on test/Spaces-v0
(every space kind). Successful generated creates are deleted at once.
"""

from __future__ import annotations

import base64
import sys
from contextlib import contextmanager
from pathlib import Path

import orjson
import pytest
import schemathesis
import schemathesis.checks as st_checks
import urllib3
import yaml
from conftest import Server
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parents[2]
OPENAPI = ROOT / "protocol" / "openapi.yaml"
MAX_INSTANCES = 8
MAX_BODY = 65536
TOKEN = "s3cret-token"
PLUGIN_ENVS = ["test/Spaces-v0", "test/Raising-v0"]

CHECKS = [
    st_checks.not_a_server_error,
    st_checks.status_code_conformance,
    st_checks.content_type_conformance,
    st_checks.response_schema_conformance,
    st_checks.response_headers_conformance,
    st_checks.negative_data_rejection,
    st_checks.unsupported_method,
]
GENERATION = settings(
    max_examples=30,
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
)


# ------------------------------------------------------------------ server


@pytest.fixture(scope="module")
def server():
    server = Server(
        *[a for env_id in PLUGIN_ENVS for a in ("--allow", env_id)],
        "--max-instances",
        str(MAX_INSTANCES),
        "--max-body-bytes",
        str(MAX_BODY),
    )
    yield server.url
    server.stop()
    # a 500 is reported by the checks; the server's log of an internal error helps to read it
    stderr = "".join(server.stderr)
    if "internal error" in stderr or "did not serialise" in stderr:
        print(stderr[-8000:], file=sys.stderr)


@pytest.fixture(scope="module")
def http(server):
    return urllib3.connection_from_url(server, maxsize=2)


def _json(response) -> dict:
    return orjson.loads(response.data)


def _create(http, body: dict) -> str:
    response = http.request(
        "POST", "/v1/instances", body=orjson.dumps(body), headers={"Content-Type": "application/json"}
    )
    assert response.status == 201, response.data
    return _json(response)["instance_id"]


def _delete(http, instance_id: str) -> None:
    http.request("DELETE", f"/v1/instances/{instance_id}")


@pytest.fixture(scope="module")
def cartpole_id(http):
    instance_id = _create(http, {"env_id": "CartPole-v1", "seed": 1})
    yield instance_id
    _delete(http, instance_id)


@pytest.fixture(scope="module")
def grid_id(http):
    instance_id = _create(http, {"env_id": "RobotGridWorld-v0", "seed": 1})
    yield instance_id
    _delete(http, instance_id)


@pytest.fixture(scope="module")
def spaces_id(http):
    instance_id = _create(http, {"env_id": "test/Spaces-v0", "seed": 1})
    yield instance_id
    _delete(http, instance_id)


def _clean_up(case, response, http) -> None:
    """Generated creates that succeed are deleted at once, so the instance limit is never the cause."""
    if case.method == "POST" and case.path == "/v1/instances" and response.status_code == 201:
        _delete(http, response.json()["instance_id"])


# ------------------------------------------------------- generated requests
# (schemathesis.pytest.from_fixture would let the config pin the path parameter,
# but its lazy loader does not run under pytest 9.2: it sets `Function._nodeid`.)

schema = schemathesis.openapi.from_path(OPENAPI)
on_instances = schema.include(path_regex=r"\{instance_id\}").exclude(method="DELETE")
on_grid = schema.include(path_regex=r"\{instance_id\}/(step|reset|render|q_star)$")
on_spaces = schema.include(path_regex=r"\{instance_id\}/(step|reset)$")


@GENERATION
@schema.parametrize()
def test_generated(case, server, http):
    response = case.call_and_validate(base_url=server, checks=CHECKS)
    _clean_up(case, response, http)


@GENERATION
@on_instances.parametrize()
def test_generated_on_cartpole(case, server, cartpole_id):
    case.path_parameters["instance_id"] = cartpole_id
    case.call_and_validate(base_url=server, checks=CHECKS)


@GENERATION
@on_grid.parametrize()
def test_generated_on_grid_world(case, server, grid_id):
    case.path_parameters["instance_id"] = grid_id
    case.call_and_validate(base_url=server, checks=CHECKS)


@GENERATION
@on_spaces.parametrize()
def test_generated_on_every_space_kind(case, server, spaces_id):
    """Dict, tuple, multi-discrete, multi-binary values, and invalid_action problems carrying those spaces."""
    case.path_parameters["instance_id"] = spaces_id
    case.call_and_validate(base_url=server, checks=CHECKS)


def test_pinned_instances_survived(http, cartpole_id, grid_id, spaces_id):
    """No generated request broke or removed the instances they ran on."""
    for instance_id in (cartpole_id, grid_id, spaces_id):
        response = http.request("GET", f"/v1/instances/{instance_id}")
        assert response.status == 200
        assert _json(response)["status"] != "broken"


# ------------------------------------------------------ hand-made requests

STRICT = [
    st_checks.not_a_server_error,
    st_checks.status_code_conformance,
    st_checks.content_type_conformance,
    st_checks.response_schema_conformance,
    st_checks.response_headers_conformance,
]


@pytest.fixture(scope="module")
def call(server):
    """call(method, path, status, **case) -> the response, validated against the operation."""

    def run(method: str, path: str, status: int, **kwargs):
        case = schema[path][method].Case(**kwargs)
        response = case.call(base_url=server)
        checks = STRICT if status < 500 else STRICT[1:]  # an expected env_error is no failure
        case.validate_response(response, checks=checks)
        assert response.status_code == status, response.text
        return response

    return run


@contextmanager
def _instance(call, body: dict):
    """Create an instance from body, yield (its description, its path parameters), delete it (204) after."""
    created = call("POST", "/v1/instances", 201, body=body).json()
    ids = {"instance_id": created["instance_id"]}
    try:
        yield created, ids
    finally:
        call("DELETE", "/v1/instances/{instance_id}", 204, path_parameters=ids)


@pytest.fixture(scope="module")
def document():
    return yaml.safe_load(OPENAPI.read_text())


@pytest.fixture(scope="module")
def validate(document):
    """validate(name, instance): check instance against components/schemas/<name> (JSON Schema 2020-12)."""
    import jsonschema
    import referencing
    from referencing.jsonschema import DRAFT202012

    registry = referencing.Registry().with_resource("urn:openapi", DRAFT202012.create_resource(document))

    def run(name: str, instance) -> None:
        validator = jsonschema.Draft202012Validator(
            {"$ref": f"urn:openapi#/components/schemas/{name}"}, registry=registry
        )
        errors = [f"{list(e.absolute_path)}: {e.message[:300]}" for e in validator.iter_errors(instance)]
        assert not errors, errors

    return run


def test_document_is_valid_openapi_31():
    from openapi_spec_validator import validate as validate_spec
    from openapi_spec_validator.readers import read_from_filename

    spec, _ = read_from_filename(str(OPENAPI))
    assert spec["openapi"].startswith("3.1")
    validate_spec(spec)


def test_problem_codes_are_those_of_errors_py(document):
    from env_server import errors

    codes = document["components"]["schemas"]["ProblemCode"]["enum"]
    assert codes == [cls.code for cls in errors.ALL]
    for cls in errors.ALL:
        name = "Problem" + cls.__name__
        props = document["components"]["schemas"][name]["properties"]
        assert props["code"] == {"const": cls.code}
        assert props["status"] == {"const": cls.status}


def test_component_examples_are_valid(document, validate):
    checked = 0
    for name, component in document["components"]["schemas"].items():
        for example in component.get("examples", []):
            validate(name, example)
            checked += 1
    assert checked >= 2


def test_schemas_accept_and_reject(validate):
    validate("Tensor", {"dtype": "float32", "shape": [4], "data": [0.01, -0.2, "inf", 0.0]})
    validate("Tensor", {"dtype": "uint8", "shape": [2, 2], "b64": "AAECAw=="})
    for bad in (
        {"dtype": "uint8", "shape": [1], "data": [1], "b64": "AQ=="},  # both forms
        {"dtype": "uint8", "shape": [1]},  # neither
        {"dtype": "uint8", "shape": [1], "data": [256]},  # out of range
        {"dtype": "int64", "shape": [1], "data": ["inf"]},  # non-finite int
        {"dtype": "bool", "shape": [1], "data": [1]},  # bool as number
        {"dtype": "float32", "shape": [1], "data": ["Infinity"]},
        {"dtype": "float32", "shape": [-1], "data": []},
        {"dtype": "complex64", "shape": [], "data": [1]},
        {"dtype": "uint8", "shape": [1], "b64": "AQ"},  # no padding
    ):
        with pytest.raises(AssertionError):
            validate("Tensor", bad)
    with pytest.raises(AssertionError):
        validate("Space", {"type": "discrete", "n": 2})
    with pytest.raises(AssertionError):
        validate("Space", {"type": "box", "shape": [1], "dtype": "float32"})
    with pytest.raises(AssertionError):  # an extra member of another code
        validate(
            "Problem",
            {
                "type": "urn:env-server:problem:not_found",
                "title": "Not found",
                "status": 404,
                "code": "not_found",
                "detail": "x",
                "env_id": "y",
            },
        )
    with pytest.raises(AssertionError):  # status of another code
        validate(
            "Problem",
            {
                "type": "urn:env-server:problem:not_found",
                "title": "Not found",
                "status": 400,
                "code": "not_found",
                "detail": "x",
            },
        )


def _problem(response, validate, code: str) -> dict:
    assert response.headers["content-type"].startswith("application/problem+json")
    body = _json(response)
    validate("Problem", body)
    assert body["code"] == code, body
    return body


def test_unknown_paths_are_not_found(http, validate):
    for path in ("/", "/v1", "/v1/nope", "/v2/info", "/v1/instances/x/step/more", "/v1/envs/"):
        response = http.request("GET", path)
        assert response.status == 404, path
        _problem(response, validate, "not_found")


def test_wrong_methods_are_not_allowed(http, validate):
    for method, path, allowed in (
        ("PUT", "/v1/info", ["GET"]),
        ("DELETE", "/v1/instances", ["GET", "POST"]),
        ("POST", "/v1/instances/abc", ["DELETE", "GET"]),
        ("GET", "/v1/instances/abc/step", ["POST"]),
        ("PATCH", "/v1/envs/CartPole-v1", ["GET"]),
    ):
        response = http.request(method, path)
        assert response.status == 405, (method, path)
        body = _problem(response, validate, "method_not_allowed")
        assert sorted(body["allowed"]) == allowed
        assert sorted(m.strip() for m in response.headers["allow"].split(",")) == allowed


def test_a_host_not_answered_is_misdirected(http, validate):
    for path in ("/v1/health", "/v1/instances", "/nope"):
        response = http.request("GET", path, headers={"Host": "evil.example"})
        assert response.status == 421, path
        assert _problem(response, validate, "host_not_allowed")["host"] == "evil.example"


def test_a_body_not_sent_as_json_is_unsupported(http, validate):
    for headers in ({"Content-Type": "text/plain"}, {}):
        response = http.request("POST", "/v1/instances", body=b'{"env_id": "CartPole-v1"}', headers=headers)
        assert response.status == 415, headers
        _problem(response, validate, "unsupported_media_type")


def test_body_too_large(call):
    body = {"env_id": "CartPole-v1", "kwargs": {"x": "a" * MAX_BODY}}
    response = call("POST", "/v1/instances", 413, body=body)
    assert response.json()["limit"] == MAX_BODY


def test_env_list_and_specs(call):
    ids = [e["id"] for e in call("GET", "/v1/envs", 200).json()["envs"]]
    for env_id in ("CartPole-v1", "LunarLander-v3", "RobotGridWorld-v0", "dm_control/reacher/easy"):
        assert env_id in ids
        spec = call("GET", "/v1/envs/{env_id}", 200, path_parameters={"env_id": env_id}).json()
        assert spec["id"] == env_id
    body = call("GET", "/v1/envs/{env_id}", 404, path_parameters={"env_id": "dm_control/nope/x"}).json()
    assert body["env_id"] == "dm_control/nope/x"


def test_the_server_serves_this_document(call, document):
    assert call("GET", "/v1/openapi.json", 200).json() == document


def test_info_and_health(call):
    assert call("GET", "/v1/health", 200).json() == {"status": "ok"}
    info = call("GET", "/v1/info", 200).json()
    assert info["limits"]["max_instances"] == MAX_INSTANCES
    assert info["limits"]["max_body_bytes"] == MAX_BODY
    assert info["auth_required"] is False


def test_create_problems(call):
    body = call("POST", "/v1/instances", 422, body={"env_id": "CartPole-v1", "kwargs": {"no_such_kwarg": 1}}).json()
    assert body["code"] == "invalid_kwargs" and body["field"]
    body = call("POST", "/v1/instances", 400, body={"env_id": "CartPole-v1", "colour": 1}).json()
    assert body["field"] == "colour"
    call("POST", "/v1/instances", 404, body={"env_id": "NoSuchEnv-v0"})


def test_single_episode_lifecycle(call, http):
    with _instance(call, {"env_id": "CartPole-v1", "seed": 3, "tensor_encoding": "base64"}) as (created, ids):
        assert created["status"] == "needs_reset" and created["vectorization"] == "none"
        assert (
            call("POST", "/v1/instances/{instance_id}/step", 409, path_parameters=ids, body={"action": 0}).json()[
                "code"
            ]
            == "not_reset"
        )
        reset = call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={"seed": 3}).json()
        assert "b64" in reset["observation"]
        bad = call("POST", "/v1/instances/{instance_id}/step", 422, path_parameters=ids, body={"action": 2}).json()
        assert bad["reason"] == "out_of_bounds" and bad["space"]["type"] == "discrete"
        for _ in range(600):
            step = call("POST", "/v1/instances/{instance_id}/step", 200, path_parameters=ids, body={"action": 1}).json()
            if step["terminated"] or step["truncated"]:
                break
        assert step["terminated"]
        assert (
            call("POST", "/v1/instances/{instance_id}/step", 409, path_parameters=ids, body={"action": 1}).json()[
                "code"
            ]
            == "episode_ended"
        )
        frame = call("GET", "/v1/instances/{instance_id}/render", 200, path_parameters=ids).json()["frame"]
        h, w, c = frame["shape"]
        assert len(base64.b64decode(frame["b64"])) == h * w * c
        call("GET", "/v1/instances/{instance_id}/q_star", 422, path_parameters=ids, query={"gamma": 0.9})
        call("GET", "/v1/instances/{instance_id}/q_star", 400, path_parameters=ids, query={"gamma": 1.0})
        listed = call("GET", "/v1/instances", 200).json()["instances"]
        assert created["instance_id"] in [i["instance_id"] for i in listed]
    call("DELETE", "/v1/instances/{instance_id}", 404, path_parameters=ids)
    call("GET", "/v1/instances/{instance_id}", 404, path_parameters=ids)


def test_refused_reset_options_leave_the_instance_usable(call):
    with _instance(call, {"env_id": "CartPole-v1", "seed": 2}) as (created, ids):
        body = call(
            "POST", "/v1/instances/{instance_id}/reset", 422, path_parameters=ids, body={"options": {"low": "abc"}}
        ).json()
        assert body["code"] == "invalid_options" and body["field"] == "options"
        call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={})
        call("POST", "/v1/instances/{instance_id}/step", 200, path_parameters=ids, body={"action": 1})


def test_vector_instance(call):
    body = {"env_id": "CartPole-v1", "num_envs": 3, "vectorization": "sync", "tensor_encoding": "json"}
    with _instance(call, body) as (created, ids):
        assert created["num_envs"] == 3 and created["vectorization"] == "sync"
        call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={"seed": [1, None, 3]})
        call("POST", "/v1/instances/{instance_id}/reset", 400, path_parameters=ids, body={"seed": [1, 2]})
        autoreset_seen = False
        for _ in range(40):
            step = call(
                "POST", "/v1/instances/{instance_id}/step", 200, path_parameters=ids, body={"action": [1, 1, 1]}
            ).json()
            assert step["reward"]["shape"] == [3]
            autoreset_seen |= any(step["autoreset"])
        assert autoreset_seen
        call("GET", "/v1/instances/{instance_id}/render", 200, path_parameters=ids, query={"index": 2})
        call("GET", "/v1/instances/{instance_id}/render", 400, path_parameters=ids, query={"index": 3})


def test_grid_world_q_star(call):
    with _instance(call, {"env_id": "RobotGridWorld-v0"}) as (created, ids):
        call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={})
        q = call("GET", "/v1/instances/{instance_id}/q_star", 200, path_parameters=ids, query={"gamma": 0.9}).json()
        states, actions = q["q"]["shape"]
        assert actions == len(q["actions"]) and len(q["terminal"]) == states
        assert q["cells"]["shape"] == [states, 2] and q["observations"]["shape"][0] == states


def test_dm_control_instance(call):
    with _instance(call, {"env_id": "dm_control/reacher/easy", "seed": 0}) as (created, ids):
        assert created["observation_space"]["type"] == "dict"
        call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={})
        step = call(
            "POST", "/v1/instances/{instance_id}/step", 200, path_parameters=ids, body={"action": [0.1, -0.1]}
        ).json()
        assert "discount" in step["info"]


def test_too_many_instances(call):
    listed = call("GET", "/v1/instances", 200).json()["instances"]
    made = []
    try:
        for _ in range(MAX_INSTANCES - len(listed)):
            made.append(call("POST", "/v1/instances", 201, body={"env_id": "CartPole-v1"}).json()["instance_id"])
        body = call("POST", "/v1/instances", 429, body={"env_id": "CartPole-v1"}).json()
        assert body["limit"] == MAX_INSTANCES
    finally:
        for instance_id in made:
            call("DELETE", "/v1/instances/{instance_id}", 204, path_parameters={"instance_id": instance_id})


def test_token(validate):
    server = Server("--token", TOKEN)
    url = server.url
    try:
        http = urllib3.connection_from_url(url)
        assert http.request("GET", "/v1/health").status == 200
        for headers in (
            {},
            {"Authorization": "Bearer wrong"},
            {"Authorization": TOKEN},
            {"Authorization": f"Basic {TOKEN}"},
            {"Authorization": f"Bearer{TOKEN}"},
            {"Authorization": f"Bearer {TOKEN[:-1]}"},
            {"Authorization": "Bearer"},
            {"Authorization": f"Bearer {TOKEN}x"},
            {"Authorization": f"Bearer x{TOKEN}"},
        ):
            response = http.request("GET", "/v1/info", headers=headers)
            assert response.status == 401, headers
            assert response.headers["www-authenticate"].startswith("Bearer")
            _problem(response, validate, "unauthorized")
        # The scheme is case-insensitive (RFC 9110, 11.1); 1*SP before the token (RFC 6750).
        for scheme in ("Bearer ", "bearer ", "BEARER ", "bEaReR ", "Bearer   "):
            response = http.request("GET", "/v1/info", headers={"Authorization": scheme + TOKEN})
            assert response.status == 200, scheme
            assert _json(response)["auth_required"] is True
        validate("ServerInfo", _json(response))
    finally:
        server.stop()


def test_every_space_kind(call):
    spec = call("GET", "/v1/envs/{env_id}", 200, path_parameters={"env_id": "test/Spaces-v0"}).json()
    assert list(spec["observation_space"]["spaces"]) == [
        "z_discrete",
        "box",
        "multi_discrete",
        "multi_binary",
        "tuple",
    ]  # key order kept
    for encoding in ("auto", "json", "base64"):
        with _instance(call, {"env_id": "test/Spaces-v0", "tensor_encoding": encoding}) as (created, ids):
            call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={"seed": 0})
            action = [
                2,
                [0.5, -0.5],
                {"dtype": "int64", "shape": [2], "data": [1, 2]},
                {"dtype": "int8", "shape": [2], "b64": "AAE="},
                {"arm": [1.5], "grip": 1},
            ]
            step = call(
                "POST", "/v1/instances/{instance_id}/step", 200, path_parameters=ids, body={"action": action}
            ).json()
            assert step["reward"] == 2.0
            bad = call(
                "POST",
                "/v1/instances/{instance_id}/step",
                422,
                path_parameters=ids,
                body={"action": action[:4] + [{"arm": [2.5], "grip": 1}]},
            ).json()
            assert bad["field"] == "action[4].arm[0]" and bad["reason"] == "out_of_bounds"
            assert bad["space"]["type"] == "box"
    with _instance(call, {"env_id": "test/Spaces-v0", "num_envs": 2}) as (created, ids):
        call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={"seed": 0})
        batched = [
            {"dtype": "int64", "shape": [2], "data": [0, 1]},
            [[0.5, -0.5], [0.0, 0.0]],
            [[1, 2], [0, 0]],
            [[0, 1], [1, 1]],
            {"arm": [[1.5], [0.0]], "grip": [1, 0]},
        ]
        for _ in range(4):  # through the autoreset after 3 steps
            call("POST", "/v1/instances/{instance_id}/step", 200, path_parameters=ids, body={"action": batched})


def test_env_errors_break_only_their_instance(call):
    with _instance(call, {"env_id": "test/Raising-v0"}) as (created, ids):
        call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={})
        step = call("POST", "/v1/instances/{instance_id}/step", 200, path_parameters=ids, body={"action": 0}).json()
        assert step["info"]["note"] == "fine" and step["info"]["count"] == 3
        assert step["info"]["array"]["shape"] == [3] and isinstance(step["info"]["obj"], str)
        body = call("POST", "/v1/instances/{instance_id}/step", 500, path_parameters=ids, body={"action": 1}).json()
        assert body["code"] == "env_error" and body["instance_id"] == ids["instance_id"]
        assert call("GET", "/v1/instances/{instance_id}", 200, path_parameters=ids).json()["status"] == "broken"
        for method, path, kwargs in (
            ("POST", "/v1/instances/{instance_id}/step", {"body": {"action": 0}}),
            ("POST", "/v1/instances/{instance_id}/reset", {"body": {}}),
            ("GET", "/v1/instances/{instance_id}/render", {}),
        ):
            assert call(method, path, 409, path_parameters=ids, **kwargs).json()["code"] == "instance_broken"
    with _instance(call, {"env_id": "test/Raising-v0"}) as (created, ids):
        call("POST", "/v1/instances/{instance_id}/reset", 200, path_parameters=ids, body={})
        assert call("GET", "/v1/instances/{instance_id}/render", 500, path_parameters=ids).json()["code"] == "env_error"
