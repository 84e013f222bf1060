"""Property-based fuzzing (hypothesis) of every codec and service input (issue 24, part 9): the
state and command codecs, JSON messages, model bytes, learning jobs, control requests, learning
progress and telemetry as the controller and ``up`` take them, the bridge's status and the
controller's telemetry as the recorder takes them, reset queries' payloads, scenario
and service config files, mocap files and ROS 2 CDR. Whatever comes, each is taken or refused
with our error (a :class:`~motionmesh.errors.MotionMeshError`), never anything else; and no
command the bridge's safety filter accepts moves a joint past its limits or faster than a period
allows.

``MOTIONMESH_FUZZ_EXAMPLES`` cases per property (default 1000, with a fixed seed: what CI runs);
the issue's 10,000 once: ``MOTIONMESH_FUZZ_EXAMPLES=10000 pytest tests/test_property_fuzz.py``.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motionmesh.errors import MotionMeshError
from motionmesh.wire import WireError, decode_command, decode_json, decode_state

EXAMPLES = int(os.environ.get("MOTIONMESH_FUZZ_EXAMPLES", "1000"))
FUZZ = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
GOLDEN = Path(__file__).resolve().parent / "data" / "golden" / "model_v1.mmm"

json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
                           lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10),
                                                                                            children, max_size=5),
                           max_leaves=20)


def _state_bytes(n, m, flags, seq, time_s, values, version=1, magic=b"MMST", reserved=0) -> bytes:
    header = struct.pack("<4sHHHHIQd", magic, version, n, m, flags, reserved, seq, time_s)
    return header + struct.pack(f"<{len(values)}d", *values)


@FUZZ
@given(st.binary(max_size=600) | st.builds(
    _state_bytes, st.integers(0, 40), st.integers(0, 3), st.integers(0, 0xFFFF), st.integers(0, 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True), st.lists(st.floats(), max_size=120),
    version=st.sampled_from([1, 1, 1, 2]), reserved=st.sampled_from([0, 0, 0, 1])))
def test_a_state_of_any_bytes_decodes_or_is_a_wire_error(data):
    try:
        state = decode_state(data)
    except WireError:
        return
    assert len(state.joint_positions) == len(state.joint_velocities) and state.object_poses.shape[1] == 7


@FUZZ
@given(st.binary(max_size=400) | st.builds(
    lambda n, flags, seq, model, values: struct.pack("<4sHHHHIQ16s", b"MMCM", 1, n, flags, 0, 0, seq, model)
    + struct.pack(f"<{len(values)}d", *values),
    st.integers(0, 40), st.integers(0, 3), st.integers(0, 2**64 - 1), st.binary(min_size=16, max_size=16),
    st.lists(st.floats(), max_size=50)))
def test_a_command_of_any_bytes_decodes_or_is_a_wire_error(data):
    try:
        command = decode_command(data)
    except WireError:
        return
    assert command.joint_positions.ndim == 1


@FUZZ
@given(st.binary(max_size=300) | json_values.map(lambda v: json.dumps(v).encode())
       | json_values.map(lambda v: json.dumps({"schema": 1, "x": v}).encode()))
def test_a_json_message_of_any_bytes_decodes_to_an_object_or_is_a_wire_error(data):
    try:
        message = decode_json(data)
    except WireError:
        return
    assert isinstance(message, dict)


@pytest.fixture(scope="module")
def golden() -> bytes:
    return GOLDEN.read_bytes()


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=8), reseal=st.booleans(),
       cut=st.none() | st.integers(0, 10**6))
def test_model_bytes_of_any_edit_load_or_are_a_model_file_error(golden, edits, reseal, cut):
    import hashlib

    from motionmesh.errors import ModelFileError
    from motionmesh.model_artifact import MeshModel

    data = bytearray(golden)
    for at, value in edits:
        data[at % len(data)] = value
    if cut is not None:
        data = data[:cut % (len(data) + 1)]
    if reseal and len(data) > 32:  # what anyone can do: the sha256 made valid again
        data[-32:] = hashlib.sha256(bytes(data[:-32])).digest()
    try:
        MeshModel.from_bytes(bytes(data))
    except ModelFileError:
        pass


@pytest.fixture(scope="module")
def job_service(tmp_path_factory):
    """The learning service's job path alone (no session, no store), its demos root a folder with one file."""
    import collections

    from learning.service import LearningConfig, LearningService

    root = tmp_path_factory.mktemp("fuzz-demos")
    (root / "a.bvh").write_text("")
    service = LearningService.__new__(LearningService)
    service.config, service.demos_root = LearningConfig(jobs_per_minute=10_000), root.resolve()
    service.jobs_refused, service.faults, service._taken = collections.Counter(), collections.Counter(), \
        collections.deque()
    service._jobs = SimpleNamespace(put_nowait=lambda job: None)
    service._publish_progress = lambda *a, **k: None
    return service, root


@FUZZ
@given(job=st.fixed_dictionaries({}, optional={
    "demos": st.none() | st.text(max_size=30) | st.just("{root}") | st.lists(st.text(max_size=10), max_size=3),
    "scenario": st.sampled_from(["box", "clap", "x", "../.."]) | st.text(max_size=10),
    "robot": st.sampled_from(["hrp4", "jvrc1"]) | st.text(max_size=10),
    "scenario_toml": st.none() | st.text(max_size=200),
    "settings": json_values}), raw=st.booleans(), junk=st.binary(max_size=50))
def test_a_learning_job_of_any_content_is_answered_and_never_raises(job_service, job, raw, junk):
    import zenoh

    service, root = job_service
    if isinstance(job.get("demos"), str):
        job["demos"] = job["demos"].replace("{root}", str(root))
    payload = junk if raw else json.dumps({"schema": 1, **job}).encode()
    answers = []
    service._on_job(SimpleNamespace(payload=zenoh.ZBytes(payload), key_expr="motionmesh/learning/jobs",
                                    reply=lambda key, data: answers.append(json.loads(data))))
    assert len(answers) == 1 and isinstance(answers[0]["ok"], bool)
    assert answers[0]["ok"] or "\n" not in answers[0]["error"]


@pytest.fixture(scope="module")
def core(robot, box_model):
    from controller.core import ControllerConfig, ControllerCore
    from controller.solve_ik import lockstep_clock
    from robot_bridge.scene import BOX_CORNER_OFFSETS

    core = ControllerCore(ControllerConfig(), clock=lockstep_clock)
    core.configure({"robot": robot.name, "joint_names": list(robot.joint_names),
                    "objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}]})
    core.activate()
    return core


@FUZZ
@given(st.binary(max_size=100) | json_values.map(lambda v: json.dumps({"schema": 1, "action": v}).encode())
       | st.sampled_from(["start", "pause", "resume", "restart"]).map(
           lambda a: json.dumps({"schema": 1, "action": a}).encode()))
def test_a_control_request_of_any_bytes_is_answered(core, data):
    from controller.service import ControllerService

    service = ControllerService.__new__(ControllerService)
    service.core, service.config = core, core.config
    import collections

    service.faults = collections.Counter()
    replies = []
    service._on_control(SimpleNamespace(key_expr="motionmesh/controller/main/control", payload=SimpleNamespace(
        to_bytes=lambda: data), reply=lambda key, payload: replies.append(json.loads(payload))))
    assert len(replies) == 1 and isinstance(replies[0]["ok"], bool)


@FUZZ
@given(st.binary(max_size=200) | json_values.map(lambda v: json.dumps(v).encode())
       | st.fixed_dictionaries({"state": st.sampled_from(["done", "running", 3]), "robot": st.sampled_from(["hrp4", 1]),
                                "task": st.sampled_from(["box", None]),
                                "model_id": st.text(alphabet="0123456789abcdef", min_size=60, max_size=66) | json_values},
                               optional={"x": json_values}).map(lambda v: json.dumps(v).encode()))
def test_a_learning_progress_of_any_bytes_is_taken_or_dropped_and_counted(data):
    """The controller's announcements (a ``done`` names the model to ask for): only a done of its
    robot and task with a 64-digit id is taken; bytes that are no JSON object are counted."""
    import collections

    from controller.service import ControllerService
    from motionmesh.wire import keys

    service = ControllerService.__new__(ControllerService)
    service.config = SimpleNamespace(robot="hrp4", task="box")
    service.faults, service._announced = collections.Counter(), None
    service._model_ready = SimpleNamespace(set=lambda: None)
    import zenoh

    service._on_progress(SimpleNamespace(key_expr=keys.learning_progress(), payload=zenoh.ZBytes(data)))
    try:
        message = decode_json(data)
    except WireError:
        assert service.faults["progress_malformed"] == 1 and service._announced is None
        return
    announced = (message.get("state") == "done" and message.get("robot") == "hrp4" and message.get("task") == "box"
                 and isinstance(message.get("model_id"), str) and len(message["model_id"]) == 64)
    assert (service._announced is not None) == announced and not service.faults


@FUZZ
@given(json_values | st.dictionaries(st.sampled_from(["done_at_s", "tick", "phase"]),
                                     json_values | st.floats(allow_nan=True, allow_infinity=True), max_size=3))
def test_a_telemetry_of_any_content_leaves_ups_end_of_run_a_finite_time_or_none(telemetry):
    """``up`` ends a run at the telemetry's ``done_at_s`` plus its tail: whatever the telemetry
    holds, the end is a finite robot time or not yet, never an error."""
    from motionmesh.app.up import _Recorder

    recorder = _Recorder.__new__(_Recorder)
    recorder.telemetry, recorder.done_at_s = telemetry if isinstance(telemetry, dict) else None, None
    recorder.states = [SimpleNamespace(time_s=5.0)]
    over = recorder.motion_over(1.0)
    assert isinstance(over, bool)
    assert recorder.done_at_s is None or np.isfinite(recorder.done_at_s)
    assert over == (recorder.done_at_s is not None and 5.0 >= recorder.done_at_s + 1.0)


@FUZZ
@given(st.dictionaries(st.sampled_from(["tick", "phase"]), json_values | st.dictionaries(
           st.sampled_from(["seq", "time_s"]), json_values | st.integers(-2**70, 2**70), max_size=2), max_size=2),
       st.dictionaries(st.sampled_from(["states_sent", "mode"]), json_values | st.integers(-2**70, 2**70), max_size=2))
def test_a_telemetry_and_status_of_any_content_leave_ups_last_tick_wait_a_yes_or_no(telemetry, status):
    """``up``'s end of run waits for the bridge's last state and the controller's tick of it: any
    status or telemetry (a hostile peer's on an open loopback) gives a yes or a no, never an error."""
    from motionmesh.app.up import _Recorder

    recorder = _Recorder.__new__(_Recorder)
    recorder.telemetry, recorder.bridge_status = telemetry, status
    recorder.states = [SimpleNamespace(seq=seq) for seq in range(10)]
    heard = recorder.last_tick_heard()
    assert isinstance(heard, bool)
    tick = telemetry.get("tick")
    assert not heard or (isinstance(tick, dict) and tick["seq"] >= 9 and status["states_sent"] <= 10)


toml_like = st.text(alphabet=st.sampled_from(list("abcdefgnorstu_=[]{}\"'.,0123456789-\n #")), max_size=200)


@FUZZ
@given(st.text(max_size=200) | toml_like | toml_like.map(lambda t: 'robot_points = ["pelvis", "chest"]\n' + t))
def test_a_scenario_file_of_any_text_loads_or_is_a_config_error(text):
    from motionmesh.config import scenario_from_text

    try:
        scenario_from_text(text, "fuzzed.toml", "fuzzed")
    except MotionMeshError as exc:
        assert "\n" not in str(exc)


@FUZZ
@given(section=st.sampled_from(["bridge", "controller", "learning", "recorder"]), body=toml_like)
def test_a_service_config_of_any_text_loads_or_is_a_config_error(tmp_path, section, body):
    from motionmesh.app.up import check_services_config

    path = tmp_path / "services.toml"
    path.write_text(f"[{section}]\n{body}")
    try:
        check_services_config(str(path))
    except MotionMeshError as exc:
        assert "\n" not in str(exc)


bvh_like = st.text(alphabet=st.sampled_from(list("HIERACHYROOTJOINTOFFSETCHANNELSMOTIONFrames:Time{}End Site\n\t -.0123456789XYZpositionrotation")),
                   max_size=300)


@FUZZ
@given(kind=st.sampled_from(["bvh", "trc", "txt"]), text=bvh_like | st.text(max_size=200),
       prefix=st.sampled_from(["", "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition "
                               "Zrotation Xrotation Yrotation\n", "PathFileType\t4\t(X/Y/Z)\tx.trc\n",
                               '{"Loop": "none", "Frames": [']))
def test_a_mocap_file_of_any_text_loads_or_is_a_demonstration_error(tmp_path, kind, text, prefix):
    from learning.demos.loader import load_demonstration

    path = tmp_path / f"clip.{kind}"
    path.write_text(prefix + text)
    try:
        load_demonstration(path)
    except MotionMeshError as exc:
        assert "\n" not in str(exc).strip()


@FUZZ
@given(st.binary(max_size=300))
def test_ros2_cdr_of_any_bytes_decodes_or_is_a_ros2_wire_error(data):
    from robot_bridge import ros2_wire

    for decode in (ros2_wire.decode_joint_state, ros2_wire.decode_imu_orientation, ros2_wire.decode_odometry_pose,
                   ros2_wire.decode_pose_stamped, ros2_wire.parse_rmw_attachment):
        try:
            decode(data)
        except ros2_wire.Ros2WireError:
            pass


@pytest.fixture(scope="module")
def safety(robot):
    from robot_bridge.safety import SafetyFilter

    return SafetyFilter(robot, 0.005)


@FUZZ
@given(data=st.data())
def test_no_command_the_safety_filter_accepts_moves_a_joint_past_its_limits_or_its_speed(robot, safety, data):
    n = len(robot.joint_names)
    before = safety.hold_target
    targets = data.draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=n - 1,
                                 max_size=n + 1) | st.lists(st.floats(-10, 10), min_size=n, max_size=n))
    seq = data.draw(st.none() | st.integers(-5, 10**6))
    verdict = safety.check(targets, seq)
    applied = safety.tick()
    if verdict.accepted:
        assert np.all(applied >= robot.lower) and np.all(applied <= robot.upper)
        assert np.all(np.abs(applied - before) <= robot.velocity_limit * 0.005 + 1e-9)
    else:
        np.testing.assert_array_equal(applied, before)


@FUZZ
@given(header=json_values, model_id=st.text(max_size=70) | st.just("ab" * 32))
def test_a_models_wire_header_of_any_content_is_taken_or_refused_by_its_signature(header, model_id):
    """The controller's signature check on what a peer put in a model's header: a reason or None,
    never an exception, and None only for a trusted signer's valid signature (none here)."""
    from motionmesh.signing import check_signature

    signature = header.get("signature") if isinstance(header, dict) else header
    trusted = frozenset(["00" * 32]) if not isinstance(signature, dict) else frozenset([str(signature.get("signer"))])
    why = check_signature(model_id, signature, trusted)
    assert isinstance(why, str)


_RECORDER: dict = {}


def _recorder(tmp_path_factory):
    """One recorder service with its recording, for every case (a recording loads the URDF)."""
    if "service" not in _RECORDER:
        from motionmesh.recording import RunRecording
        from motionmesh.robots.registry import load_robot
        from recorder.service import RecorderService

        service = RecorderService(tmp_path_factory.mktemp("fuzz_recorder") / "run.rrd")
        service.recording = RunRecording(service.out, load_robot("hrp4"))
        service.recording.set_meta({"objects": []})
        _RECORDER["service"] = service
    return _RECORDER["service"]


hostile_times = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([1e300, -1e12, 2e9])


@FUZZ
@given(kind=st.sampled_from(["status", "telemetry"]),
       message=st.fixed_dictionaries({}, optional={
           "mode": json_values, "tripped": json_values, "commands_rejected": json_values | hostile_times,
           "time_s": json_values | hostile_times,
           "tick": json_values | st.fixed_dictionaries({}, optional={
               "time_s": json_values | hostile_times, "c_cf": json_values | hostile_times,
               "compute_ms": json_values | hostile_times, "iterations": json_values, "frame": json_values,
               "model_id": json_values, "outcome": json_values, "reason": json_values}),
           "holds": json_values}))
def test_a_status_or_telemetry_of_any_content_is_recorded_or_counted_and_buffers_no_unholdable_time(
        kind, message, tmp_path_factory):
    """The recorder buffers the telemetry's and status's scalars until its next flush: a row at a
    time rerun cannot hold (NaN, 1e300 s) would lose that flush's whole column, so it is refused
    as it comes, counted, and the recorder goes on."""
    from motionmesh.recording import MAX_TIME_S

    service = _recorder(tmp_path_factory)
    bad = service.bad_messages
    data = json.dumps({"schema": 1, **message}, allow_nan=True).encode()
    service._take(kind, data)  # never raises: counted if it cannot be recorded
    assert service.bad_messages - bad in (0, 1)
    for times, rows in service.recording._scalars.values():
        assert all(np.isfinite(t) and abs(t) <= MAX_TIME_S for t in times) and len(times) == len(rows)


@FUZZ
@given(st.none() | st.binary(max_size=300) | st.builds(lambda v: json.dumps({"action": v}).encode(), json_values))
def test_a_reset_query_of_any_payload_asks_for_a_known_action_or_is_refused_by_name(payload):
    """The bridge's reset queryable reads its action from the query's payload, whatever it holds."""
    from robot_bridge.service import _reset_action

    action = _reset_action(None if payload is None else SimpleNamespace(to_bytes=lambda: payload))
    assert isinstance(action, str)
    request = json.loads(payload) if payload and payload.startswith(b'{"action"') else None
    if request is not None and isinstance(request["action"], str):
        assert action == request["action"]
