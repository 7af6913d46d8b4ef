"""The OpenAPI links of service.api.links, as the app's schema (GET /openapi.json) publishes
them: each names an operation the schema has, each of its parameters is one of that
operation's (a qualified one, ``header.X-Lease-Token``, in its place), and each value read
from the response names a field of that response's schema."""

from __future__ import annotations

import pytest

from service.api import links

DEFINED = {"EXPERIMENT": links.EXPERIMENT, "MAP": links.MAP, "DATASET": links.DATASET, "RUN": links.RUN,
           "CLAIM": links.CLAIM}
METHODS = {"get", "put", "post", "delete", "patch", "head", "options", "trace"}


@pytest.fixture
def schema(client):
    res = client.get("/openapi.json")
    assert res.status_code == 200
    return res.json()


def operations(schema: dict) -> dict[str, dict]:
    return {op["operationId"]: op for item in schema["paths"].values() for method, op in item.items()
            if method in METHODS}


def published_links(schema: dict) -> list[tuple[str, str, str, dict]]:
    """(source operation, status, link name, link) of every link in the schema."""
    return [(op["operationId"], status, name, link) for op in operations(schema).values()
            for status, response in op.get("responses", {}).items()
            for name, link in (response.get("links") or {}).items()]


def deref(schema: dict, node: dict) -> dict:
    """A schema node with its ``$ref`` (``#/components/schemas/X``) followed, and a nullable
    ``anyOf`` [X, null] taken as X."""
    while True:
        if "$ref" in node:
            target = schema
            for part in node["$ref"].removeprefix("#/").split("/"):
                target = target[part]
            node = target
        elif "anyOf" in node:
            (node,) = [n for n in node["anyOf"] if n.get("type") != "null"]
        else:
            return node


def field_of(schema: dict, response_schema: dict, pointer: str) -> dict:
    """The schema of the field ``pointer`` (``/runs/0/id``) names in a response; KeyError if none."""
    node = deref(schema, response_schema)
    for part in pointer.strip("/").split("/"):
        node = deref(schema, node["items"] if part.isdigit() else node["properties"][part])
    return node


def test_every_defined_link_is_published(schema):
    published = {(source, status, name) for source, status, name, _ in published_links(schema)}
    for preset, responses in DEFINED.items():
        for status, response in responses.items():
            for name in response["links"]:
                assert any(n == name and s == str(status) for _, s, n in published), (preset, name)
    assert len(published) == sum(len(r["links"]) for responses in DEFINED.values() for r in responses.values())


def test_every_link_names_an_operation_of_the_schema_and_its_parameters(schema):
    ops = operations(schema)
    found = published_links(schema)
    assert found  # the schema has links to check
    for source, status, name, link in found:
        target = ops.get(link["operationId"])
        assert target is not None, f"{source} {status} {name}: no operation {link['operationId']!r}"
        parameters = {(p["in"], p["name"].lower()) for p in target.get("parameters", [])}
        for parameter in link.get("parameters", {}):
            where, _, named = parameter.rpartition(".")
            if where:  # qualified: path., query., header., cookie.
                assert (where, named.lower()) in parameters, (source, name, parameter)
            else:
                assert named.lower() in {n for _, n in parameters}, (source, name, parameter)


def test_every_value_a_link_reads_from_the_response_is_a_field_of_it(schema):
    ops = operations(schema)
    for source, status, name, link in published_links(schema):
        content = ops[source]["responses"][status].get("content", {})
        response_schema = content.get("application/json", {}).get("schema")
        for parameter, expression in link.get("parameters", {}).items():
            if not (isinstance(expression, str) and expression.startswith("$response.body#")):
                continue  # a constant ("points")
            assert response_schema is not None, (source, name)
            try:
                field_of(schema, response_schema, expression.removeprefix("$response.body#"))
            except KeyError:
                pytest.fail(f"{source} {status} {name}: {parameter} reads {expression}, not in the response")


def test_a_link_to_an_operation_the_schema_lacks_would_be_found(schema):
    """The checks above can fail: a link to a made-up operation or parameter is caught."""
    ops = operations(schema)
    assert "no_such_operation" not in ops
    heartbeat = {(p["in"], p["name"].lower()) for p in ops["heartbeat"]["parameters"]}
    assert ("header", "x-lease-token") in heartbeat and ("query", "x-lease-token") not in heartbeat
    claim = ops["claim"]["responses"]["200"]["content"]["application/json"]["schema"]
    assert field_of(schema, claim, "/lease_token")
    with pytest.raises(KeyError):
        field_of(schema, claim, "/no_such_field")
