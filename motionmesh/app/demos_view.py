"""``motionmesh demos view``: demonstrations as a rerun recording, the human beside the robot.

Each demonstration is read and retargeted as ``motionmesh learn`` does it (at the learning
rate), and recorded one after the other on the ``sim_time`` timeline, with an event at each
start: the human's keypoints (labelled) and bones (:data:`learning.retarget.KEYPOINT_PARENT`)
at ``HUMAN_SHIFT_M`` to the robot's left, the robot from its URDF in the retargeted postures
(the same entities as a run's recording, :class:`motionmesh.recording.RunRecording`, with its
joint series and COM margin), and the object's points and edges beside each of them. So a user
sees what the retargeting did: the robot's proportions, its hands where the human's were on the
box, its feet flat.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motionmesh.errors import MotionMeshError
from motionmesh.recording import recording_path

#: Where the human is drawn, relative to the robot (world frame, m): beside it, to its left.
HUMAN_SHIFT_M = (0.0, 1.0, 0.0)
TIMELINE = "sim_time"
#: A pause between two demonstrations on the timeline, s.
GAP_S = 0.5


def _bones(names) -> np.ndarray:
    """(B, 2) keypoint index pairs, child and parent, of the keypoints present."""
    from learning.retarget import KEYPOINT_PARENT

    index = {name: k for k, name in enumerate(names)}
    return np.array([(index[c], index[p]) for c, p in KEYPOINT_PARENT.items() if p and c in index and p in index],
                    dtype=np.int64).reshape(-1, 2)


def _box_edges(n: int) -> np.ndarray:
    """The 12 edges of a box's 8 corners in ``box_c{k}`` order (corners differing in one bit)."""
    if n != 8:
        return np.zeros((0, 2), dtype=np.int64)
    return np.array([(a, a | bit) for a in range(8) for bit in (1, 2, 4) if not a & bit], dtype=np.int64)


def write_demos_recording(paths, robot_name: str, out, progress=None, import_options: dict | None = None) -> dict:
    """Write ``out`` (.rrd) from the demonstrations under ``paths``; what it holds."""
    import rerun as rr

    from learning.demonstration import LEARNING_RATE_HZ
    from learning.demos.loader import find_demonstration_files, load_demonstration
    from learning.retarget import Retargeter
    from motionmesh.recording import RunRecording
    from motionmesh.recording_blueprint import demos_blueprint
    from motionmesh.robots.registry import load_robot
    from motionmesh.wire import StateMessage

    out = recording_path(out)
    files = find_demonstration_files([str(p) for p in paths])
    if not files:
        raise MotionMeshError(f"no demonstration files in {', '.join(map(str, paths))}")
    demos = [load_demonstration(path, **(import_options or {})).resampled(LEARNING_RATE_HZ) for path in files]
    robot = load_robot(robot_name)
    retargeter = Retargeter(robot)
    tmp = out.with_name(out.name + ".partial")
    recording = RunRecording(tmp, robot, application_id="motionmesh-demos", blueprint=demos_blueprint(robot.joint_names))
    rec, shift = recording.rec, np.asarray(HUMAN_SHIFT_M, dtype=float)
    for entity in ("/human/keypoints", "/human/bones", "/human/object", "/robot_object"):
        rec.log(entity, rr.CoordinateFrame("world"), static=True)
    start, seq, summary = 0.0, 0, []
    try:
        for path, demo in zip(files, demos):
            result = retargeter.retarget(demo, progress)
            n = len(result.q)
            times = start + np.arange(n) / demo.rate_hz
            rec.set_time(TIMELINE, duration=float(start))
            rec.log("/events", rr.TextLog(f"{Path(path).name}: {n} frames, {demo.source_format}, retargeting "
                                          f"rms {result.target_error_rms_m * 100:.1f} cm"))
            joints = result.joint_angles
            for k in range(n):
                q = result.q[k]
                recording.add_state(StateMessage(seq, float(times[k]), joints[k], np.zeros(joints.shape[1]),
                                                 q[:3], q[3:7], np.zeros((0, 7)), None))
                seq += 1
            recording.flush()
            index = [rr.TimeColumn(TIMELINE, duration=times)]
            human = result.human_points + shift
            names = list(result.point_names)
            rec.log("/human/keypoints", rr.Points3D.from_fields(labels=names, radii=0.012, colors=[(90, 170, 240)]),
                    static=True)
            rec.send_columns("/human/keypoints", indexes=index,
                             columns=rr.Points3D.columns(positions=human.reshape(-1, 3)).partition([len(names)] * n))
            bones = _bones(names)
            if len(bones):
                rec.log("/human/bones", rr.LineStrips3D.from_fields(colors=[(90, 170, 240)], radii=0.006), static=True)
                rec.send_columns("/human/bones", indexes=index, columns=rr.LineStrips3D.columns(
                    strips=human[:, bones].reshape(-1, 2, 3)).partition([len(bones)] * n))
            objects = result.object_points
            edges = _box_edges(objects.shape[1])
            for entity, offset in (("/human/object", shift), ("/robot_object", np.zeros(3))):
                if objects.shape[1] and len(edges):
                    rec.log(entity, rr.LineStrips3D.from_fields(colors=[(230, 180, 50)], radii=0.004), static=True)
                    rec.send_columns(entity, indexes=index, columns=rr.LineStrips3D.columns(
                        strips=(objects[:, edges] + offset).reshape(-1, 2, 3)).partition([len(edges)] * n))
            summary.append({"path": str(path), "frames": n, "retarget_rms_m": float(result.target_error_rms_m)})
            start = float(times[-1]) + GAP_S
        recording.close()
    except BaseException:
        recording.rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(out)  # whole, or not at all
    return {"out": str(out), "demonstrations": summary}
