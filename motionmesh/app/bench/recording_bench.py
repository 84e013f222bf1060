"""A run's rerun recording against its budget: a 10-minute box run under 500 MB.

The box's reproduction (kinematic, in process) is replayed into the recorder's own
:class:`motionmesh.recording.RunRecording` as the wire would carry it: a state per 5 ms, the
command answering it, the controller's telemetry at 10 Hz with its frame and model, the bridge's
status at 10 Hz, the mesh layers at their 20 Hz, for ``duration_s`` of robot time. The file is
written for real and measured; so is the time the recorder took per state (the recorder
process must keep up with 200 Hz).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

DURATION_S = 600.0


def recording_size(model, duration_s: float = DURATION_S) -> dict:
    """``mb`` written, ``mb_per_10_min``, ``states``, ``mesh_frames`` and ``ms_per_state``."""
    from motionmesh.app import reproduce as rp
    from motionmesh.kinematics import RobotKinematics
    from motionmesh.recording import RunRecording
    from motionmesh.robots.registry import load_robot
    from motionmesh.wire import CommandMessage, StateMessage
    from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

    rec = rp.run_with_reference(model, rp.ReproductionSettings())[0]
    robot = load_robot(model.robot)
    kin = RobotKinematics(robot, ())
    joints = kin.joint_angles(rec.q)
    poses = np.array([np.concatenate(box_pose_from_corners(points[-8:], level=False)) for points in rec.points])
    model_id = model.model_id
    n_frames, states = len(rec.q), int(round(duration_s / 0.005))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.rrd"
        recording = RunRecording(path, robot)
        recording.set_meta({"objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}]})
        recording.set_model(model)
        started = time.perf_counter()
        for seq in range(states):
            frame = seq % n_frames  # the motion again and again
            t = seq * 0.005
            if seq % 20 == 0:
                recording.add_telemetry({"holds": {"not started": 1}, "tick": {
                    "seq": seq, "time_s": t, "phase": "running", "frame": float(frame), "c_cf": float(rec.c_cf[frame]),
                    "compute_ms": 0.6, "iterations": [2, 3], "outcome": "full", "reason": "", "model_id": model_id[:16]}})
                recording.add_status({"mode": "running", "time_s": t, "commands_rejected": 0})
            q = rec.q[frame]
            recording.add_state(StateMessage(seq, t, joints[frame], np.zeros(joints.shape[1]), q[:3], q[3:7],
                                             poses[frame][None], None))
            recording.add_command(CommandMessage(seq, joints[frame], model_id, False))
        recording.close()
        seconds = time.perf_counter() - started
        size = path.stat().st_size
    return {"duration_s": duration_s, "states": states, "mesh_frames": recording.mesh_frames_recorded,
            "mb": round(size / 1e6, 1), "mb_per_10_min": round(size / 1e6 * 600.0 / duration_s, 1),
            "ms_per_state": round(seconds / states * 1e3, 4)}
