"""Run recordings (``motionmesh.recording``), read back with rerun's own reader."""

import numpy as np
import pytest

from motionmesh.recording import RunRecording
from motionmesh.wire import CommandMessage, StateMessage

BOX_POINTS = [[x, y, z] for x in (-0.1, 0.1) for y in (-0.08, 0.08) for z in (-0.05, 0.05)]


def read_recording(path) -> dict:
    """{entity path: {column name: values over all its chunks' rows, in time order}} (static and
    temporal chunks alike), from ``rerun.chunk.RrdReader``."""
    import rerun.chunk as chunk

    out: dict = {}
    for piece in chunk.RrdReader(str(path)).store().stream():
        batch = piece.to_record_batch()
        columns = out.setdefault(piece.entity_path, {})
        for name in batch.schema.names:
            if ":" in name or name == "sim_time":  # the components, and our timeline
                columns.setdefault(name, []).extend(batch.column(name).to_pylist())
    for columns in out.values():  # chunks may arrive out of time order
        if "sim_time" in columns:
            order = np.argsort([t.total_seconds() if hasattr(t, "total_seconds") else t for t in columns["sim_time"]],
                               kind="stable")
            for name in columns:
                if len(columns[name]) == len(order):
                    columns[name] = [columns[name][i] for i in order]
    return out


def _scalars(column) -> np.ndarray:
    return np.array([v[0] if isinstance(v, list) else v for v in column], dtype=float)


def test_a_run_is_recorded_as_columns_that_read_back_as_the_states_and_commands(robot, tmp_path):
    n = len(robot.joint_names)
    path = tmp_path / "run.rrd"
    recording = RunRecording(path, robot, flush_every=64)
    recording.set_meta({"objects": [{"name": "box", "points": BOX_POINTS}],
                        "obstacles": [{"centre": [0.5, 0.0, 0.35], "half_extents": [0.2, 0.4, 0.35]}]})
    rng = np.random.default_rng(0)
    states, commands = [], []
    for seq in range(300):
        joints = rng.uniform(robot.lower, robot.upper)
        box = [0.4, 0.0, 0.85 + 0.001 * seq, 0.0, 0.0, 0.0, 1.0]
        state = StateMessage(seq, seq * 0.005, joints, np.zeros(n), [0.0, 0.0, 0.75 + 1e-4 * seq], [0, 0, 0, 1.0],
                             np.array([box]), False)
        recording.add_state(state)
        recording.add_state(state)  # a repeated state (the bridge before a controller answers) counts once
        if seq >= 2:  # commands come a period or two after their state
            command = CommandMessage(seq - 2, joints * 0.5, "", False)
            recording.add_command(command)
            commands.append(command)
        states.append(state)
        if seq % 20 == 0:
            recording.add_telemetry({"tick": {"time_s": seq * 0.005, "c_cf": 0.01 * seq, "compute_ms": 0.5,
                                              "iterations": [3, 4], "outcome": "hold" if seq < 100 else "full",
                                              "reason": "not started" if seq < 100 else ""}})
    recording.add_status({"mode": "running", "time_s": 0.0})
    recording.add_status({"mode": "holding", "tripped": "sole_slip: 3.0 cm", "time_s": 1.0})
    recording.close()

    data = read_recording(path)
    assert recording.states_recorded == 300
    # the robot from its URDF, moved by its joints and its base
    assert any(e.startswith(f"/{robot.name}/") for e in data) and "/tf_static" in data
    knee = robot.joint_names.index("R_KNEE_P")
    measured = _scalars(data["/joints/R_KNEE_P/measured"]["Scalars:scalars"])
    np.testing.assert_allclose(measured, [s.joint_positions[knee] for s in states])
    assert len(data["/transforms/R_KNEE_P"]["Transform3D:quaternion"]) == 300
    base = np.array(data["/transforms/base"]["Transform3D:translation"]).reshape(-1, 3)
    np.testing.assert_allclose(base[:, 2], [s.base_position[2] for s in states])
    assert set(np.ravel(data["/transforms/base"]["Transform3D:child_frame"])) == {"WAIST_LINK"}
    # every command that came, at the time of the state it answers
    commanded = _scalars(data["/joints/R_KNEE_P/commanded"]["Scalars:scalars"])
    np.testing.assert_allclose(commanded, [c.joint_positions[knee] for c in commands])
    # the box in its measured pose, the table as it was described
    box = np.array(data["/transforms/objects/box"]["Transform3D:translation"]).reshape(-1, 3)
    np.testing.assert_allclose(box[:, 2], 0.85 + 0.001 * np.arange(300))
    assert np.allclose(data["/world/objects/box"]["Boxes3D:half_sizes"][0], [[0.1, 0.08, 0.05]])
    assert "/world/obstacles/0" in data
    # the controller's series and the events
    np.testing.assert_allclose(_scalars(data["/controller/c_cf"]["Scalars:scalars"]), 0.01 * np.arange(0, 300, 20))
    events = [t[0] if isinstance(t, list) else t for t in data["/events"]["TextLog:text"]]
    assert events == ["controller holds: not started", "bridge: running", "controller steps (full)",
                      "bridge: holding (tripped: sole_slip: 3.0 cm)"]  # in time order


def test_the_recorder_refuses_what_it_cannot_write(tmp_path):
    from motionmesh.errors import MotionMeshError
    from recorder.service import RecorderService

    with pytest.raises(MotionMeshError, match="ends in .rrd"):
        RecorderService(tmp_path / "run.txt")
    with pytest.raises(MotionMeshError, match="does not exist"):
        RecorderService(tmp_path / "nowhere" / "run.rrd")
    (tmp_path / "run.rrd").write_bytes(b"")
    assert RecorderService(tmp_path / "run.rrd").out.name == "run-1.rrd"  # a restart keeps the first file
