"""Cross-implementation check: the official TypeScript MCAP reader (@mcap/core under Node) reads wbik
logs — a service log and a log recovered after SIGKILL — and protobufjs decodes every message with
the schema embedded in the file; the results must equal what the Python side wrote and reads.

``/robot_description`` is a ROS 2 ``std_msgs/msg/String`` channel (CDR) beside the protobuf ones:
it is decoded with @foxglove/rosmsg2-serialization, as Foxglove's URDF layer reads a topic source.

Node is part of the test machine (see the Makefile, which runs ``npm ci`` in tests/ts): without it
this test fails rather than skips.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from wbik.core import Configuration, load_robot
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.mcaplog import recover
from wbik.server.mcaplog.reading import decode_all, read_log
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import solve_pb2

from wbik_client import WbikClient, WbikError
from wbik_client.client import make_request

TS = Path(__file__).resolve().parent / "ts"
ROBOT = load_robot("go1")
STAND = Configuration(ROBOT, ROBOT.q_stand)


def node_read(path: Path) -> dict:
    node = shutil.which("node")
    assert node, "node is not installed: the TypeScript MCAP cross-check needs Node 20 (apt-get install nodejs)"
    if not (TS / "node_modules" / ".package-lock.json").exists():
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund"], cwd=TS, check=True, capture_output=True, timeout=300)
    out = subprocess.run([node, str(TS / "read_log.mjs"), str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture
def service_log(router, tmp_path):
    path = tmp_path / "ts.mcap"
    app = ServiceApp(AppOptions(zenoh=ZenohOptions(mode="peer", connect=[router]),
                                log_path=str(path), log_visual_rate=0))
    try:
        with WbikClient("go1", connect=[router], timeout=10) as c:
            assert c.wait_for_service(10)
            for k in range(10):
                feet = {f: (STAND.position(f) + [0.005 * k, 0, 0.01 * (k % 3)]).tolist() for f in ROBOT.feet}
                c.call(make_request(feet, (ROBOT.q_stand[:3].tolist(), [0, 0, 0, 1]), request_id=f"t{k}"))
            with pytest.raises(WbikError):
                c.call(make_request({"nose": [0, 0, 0]}, request_id="t-bad"))
    finally:
        app.close()
    return path


def check_same(path: Path) -> dict:
    js = node_read(path)
    py = read_log(path)
    assert py.complete
    assert js["decoded"] == len(py.messages) == int(js["statistics"]["messageCount"])
    counts: dict[str, int] = {}
    for m in py.messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert {t: c["count"] for t, c in js["channels"].items()} == counts
    assert {t: c["schema"] for t, c in js["channels"].items()} == py.channels
    assert {t: c["encoding"] for t, c in js["channels"].items() if c["encoding"] != "protobuf"} == {
        "/robot_description": "cdr"}  # the one ROS 2 channel
    decoded = list(decode_all(py))
    reqs = [(m, d) for m, d in decoded if m.schema == "wbik.v1.SolveRequest"]
    reps = [d for m, d in decoded if m.schema == "wbik.v1.SolveReply"]
    errs = [d for m, d in decoded if m.schema == "wbik.v1.ErrorReply"]
    assert [r["id"] for r in js["requests"]] == [d.request_id for _, d in reqs]
    assert [int(r["logTime"]) for r in js["requests"]] == [m.log_time for m, _ in reqs]  # 64-bit times intact
    assert [int(r["publishTime"]) for r in js["requests"]] == [m.publish_time for m, _ in reqs]
    assert [r["feet"] for r in js["requests"]] == [[t.frame for t in d.feet] for _, d in reqs]
    assert [r["id"] for r in js["replies"]] == [d.request_id for d in reps]
    # doubles bit for bit
    assert [r["jointPositions"] for r in js["replies"]] == [list(d.joint_positions) for d in reps]
    assert [r["status"] for r in js["replies"]] == [solve_pb2.SolveStatus.Name(d.status) for d in reps]
    assert [(e["id"], e["code"], e["field"]) for e in js["errors"]] == [
        (d.request_id, solve_pb2.ErrorCode.Name(d.code), d.field) for d in errs
    ]
    tfs = [d for m, d in decoded if m.schema == "foxglove.FrameTransforms"]
    assert js["tf"] == [[[t.parent_frame_id, t.child_frame_id, t.translation.x, t.translation.y,
                          t.translation.z] for t in d.transforms] for d in tfs]
    assert js["metadata"] == py.metadata
    return js


def test_typescript_reader_agrees_on_a_service_log(service_log):
    js = check_same(service_log)
    assert len(js["requests"]) == 11 and len(js["replies"]) == 10 and len(js["errors"]) == 1
    assert len(js["tf"]) == 10
    assert js["robotDescriptionLength"] == len(ROBOT.urdf_path.read_text())
    # decoded by @foxglove/rosmsg2-serialization as Foxglove does, under a schema name its URDF layer
    # accepts for a topic source (Lichtblick's URDF_TOPIC_SCHEMAS: std_msgs/String, std_msgs/msg/String)
    desc = js["robotDescription"]
    assert desc["schema"] in ("std_msgs/String", "std_msgs/msg/String") and desc["encoding"] == "cdr"
    assert desc["data"] == ROBOT.urdf_path.read_text()
    assert js["metadata"]["wbik"]["robot"] == "go1"


def test_typescript_reader_agrees_on_a_recovered_log(service_log, tmp_path):
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(service_log.read_bytes()[: service_log.stat().st_size * 2 // 3])
    rep = recover(torn)
    assert rep.ok and rep.messages > 0
    js = check_same(torn)
    assert js["library"] == "wbik (recovered)" and "wbik.recovery" in js["metadata"]
