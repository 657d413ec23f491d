"""schemathesis against the app's own OpenAPI schema, over HTTP, with the real service fed a live scene: no
5xx and no response that breaks the schema (status codes, content types, bodies, headers), for every
operation but the endless stream."""
from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis import checks

from testbed.api_live import real_service, scene_player, serve, wait_for

TOKEN = "schema-test-token"
CHECKS = [checks.not_a_server_error, checks.status_code_conformance, checks.content_type_conformance,
          checks.response_schema_conformance, checks.response_headers_conformance]


def test_every_operation_conforms_to_the_schema(tmp_path):
    with real_service(tmp_path) as service, serve(service, token=TOKEN) as client, scene_player(service) as scene:
        scene.approach()  # a live scene: fresh inputs (ready), tracks with forecasts, collision episodes
        wait_for(lambda: client.get("/api/v1/ready").status_code == 200 and service.tracks(), 10.0, what="ready")
        base = str(client.base_url)
        schema = schemathesis.openapi.from_url(f"{base}/openapi.json").exclude(path="/api/v1/stream")
        operations = [result.ok() for result in schema.get_all_operations()]
        assert len(operations) == 15, [op.label for op in operations]  # 12 + the event page's picture and frames
        failures = []
        for op in operations:
            @settings(max_examples=40, deadline=None, database=None,
                      suppress_health_check=list(HealthCheck))
            @given(case=op.as_strategy())
            def run(case):
                case.call_and_validate(base_url=base, headers={"Authorization": f"Bearer {TOKEN}"}, checks=CHECKS)

            try:
                run()
            except Exception as err:  # collect all operations' failures, then report them together
                failures.append(f"{op.label}: {err}")
        assert not failures, "\n\n".join(failures)
