"""Schemathesis (4.32.5) against the gateway's own OpenAPI, with and without the token (issue 18): every
operation, valid (positive) and invalid (negative) generated input, bounded examples, and not one response
≥ 500. The app runs against the sim double over real Zenoh sessions, so launches that validate really start
episodes (two at a time: the rest get 429)."""

from __future__ import annotations

from collections import Counter

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from test_api import AUTH, make_client

#: Examples per operation, generation mode and token variant: the whole run stays within about a minute.
MAX_EXAMPLES = 15


@pytest.fixture
def api_schema(sim, client_bus, tmp_path):
    client, mgr = make_client(client_bus, tmp_path, open_reads=False, max_concurrent_episodes=2)
    with client:
        yield schemathesis.openapi.from_asgi("/openapi.json", client.app)
    mgr.close()
    mgr.registry.close()


@pytest.mark.parametrize("token", [True, False], ids=["with-token", "without-token"])
def test_no_response_is_a_server_error(api_schema, token: bool) -> None:
    headers = AUTH if token else {}
    statuses: Counter = Counter()
    errors: list[str] = []
    operations = [r.ok() for r in api_schema.get_all_operations()]
    assert len(operations) >= 10  # every route of the API, not a subset
    for op in operations:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):

            @given(case=op.as_strategy(generation_mode=mode))
            @settings(
                max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True
            )
            def run(case) -> None:
                response = case.call(headers=headers)
                statuses[response.status_code] += 1
                if response.status_code >= 500:
                    where = f"{case.method} {case.formatted_path}"
                    errors.append(f"{where} -> {response.status_code}: {response.text[:300]}")

            try:
                run()
            except Unsatisfiable:  # nothing to make invalid (an operation without parameters or body)
                assert mode is GenerationMode.NEGATIVE, op.label
    print(f"token={token}: {sum(statuses.values())} calls, statuses {dict(sorted(statuses.items()))}")
    assert not errors, "\n".join(errors[:20])
    assert sum(statuses.values()) >= len(operations) * 2 * 5
    if not token:  # without it only reads of open routes get anywhere: everything else is refused
        assert statuses[401] > 0
