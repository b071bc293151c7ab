"""One documented status schema (docs/status.schema.json): the reports of a solving run, a run waiting for sensors,
the /proc_control/status topic, the health endpoint and "no control process" all validate against it."""

from __future__ import annotations

import json
import subprocess
import time

import jsonschema
import pytest
from test_node import _submerge_waypoint, make_rig

from conftest import ROOT, free_port
from proc_control.mpc import MpcStatus
from proc_control.node import NodeStatus, status_name

SCHEMA = json.loads((ROOT / 'docs' / 'status.schema.json').read_text())
DOC = (ROOT / 'docs' / 'status.md').read_text()


def _valid(report: dict) -> dict:
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    jsonschema.validate(report, SCHEMA, cls=jsonschema.Draft202012Validator)
    return report


def test_status_is_a_name_in_both_kinds_of_run() -> None:
    solving = make_rig()
    solving.run_for(0.3)
    solving.mode(11)
    solving.send('add_pose', _submerge_waypoint(1.0))
    solving.run_for(2.0)
    waiting = make_rig()
    waiting.silent |= {'imu', 'dvl', 'depth'}
    waiting.run_for(1.5)
    a, b = _valid(solving.node.health()), _valid(waiting.node.health())
    assert (a['status'], a['status_code'], a['mpc_status']) == ('SOLVED', 1, 1)
    assert (b['status'], b['status_code']) == ('WAITING_FOR_SENSORS', int(NodeStatus.WAITING_FOR_SENSORS))
    assert a['healthy'] and not b['sensor_on']
    # the latched topic carries the same report, as JSON text
    for rig, name in ((solving, 'SOLVED'), (waiting, 'WAITING_FOR_SENSORS')):
        topic = [_valid(json.loads(m.data)) for m in rig.outputs['status']]
        assert topic and topic[-1]['status'] == name
        assert all(isinstance(r['status'], str) for r in topic)


def test_every_status_name_is_documented_and_codes_round_trip() -> None:
    for kind in (NodeStatus, MpcStatus):
        for member in kind:
            assert status_name(int(member)) == member.name
            assert f'`{member.name}`' in DOC, f'{member.name} missing from docs/status.md'
    assert status_name(99) == 'UNKNOWN_99'


def test_schema_refuses_a_numeric_status_and_missing_fields() -> None:
    rig = make_rig()
    rig.run_for(0.2)
    report = rig.node.health()
    with pytest.raises(jsonschema.ValidationError):
        _valid({**report, 'status': 1})
    with pytest.raises(jsonschema.ValidationError):
        _valid({k: v for k, v in report.items() if k != 'status_code'})
    _valid({**report, 'a_new_field': {'x': 1}})  # extensible: readers ignore what they do not know


def _status(python: str, port: int) -> tuple[int, dict]:
    proc = subprocess.run(
        [python, '-m', 'proc_control', 'status', '--json', '--port', str(port)],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    return proc.returncode, json.loads(proc.stdout)


def test_health_endpoint_and_no_process_validate(python: str) -> None:
    port = free_port()
    code, report = _status(python, port)
    assert code == 1 and _valid(report)['healthy'] is False and 'no control process answers' in report['error']
    node = subprocess.Popen(
        [python, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--duration', '30', '--health-port', str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            code, report = _status(python, port)
            if report.get('status'):
                break
            time.sleep(0.2)
        # no sensors on the in-process bus: waiting (healthy: nothing has gone stale yet)
        assert _valid(report)['status'] == 'WAITING_FOR_SENSORS' and report['vehicle'] == 'auv8'
        assert code == (0 if report['healthy'] else 1)
    finally:
        node.terminate()
        node.communicate(timeout=20)
