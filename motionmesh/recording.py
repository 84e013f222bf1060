"""A run as a rerun recording (``.rrd``, rerun-sdk's own file sink), built from what the wire
carries: the robot's states, the controller's commands and telemetry, the bridge's status.

The recorder service (``recorder/``) feeds it from Zenoh; nothing here touches the wire, so a
test, ``reproduce`` or a replay can feed it too. It buffers the 200 Hz series and sends them as
columns (``send_columns``) every :attr:`RunRecording.flush_every` states.

What it holds, on the ``sim_time`` timeline (the states' ``time_s``):

* ``/hrp4/...``: the robot from its URDF (rerun's URDF loader, static), moved by
  ``/transforms/<joint>`` (each joint's transform, from rerun's ``UrdfJoint``) and
  ``/transforms/base`` (the measured floating base: frame ``world`` to the URDF's root link);
* ``/world/objects/<name>``: each object from the bridge's meta as a box in its measured pose;
* ``/joints/<joint>/measured`` and ``/joints/<joint>/commanded``: rad;
* ``/controller/c_cf``, ``/controller/tick_ms``, ``/controller/iterations``: from telemetry
  (its newest tick, 10 Hz);
* ``/events``: text (holds and their reasons, the bridge's mode and trips, models swapped).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: States buffered before their columns are sent (1 s at 200 Hz).
FLUSH_EVERY = 200
#: The newest states kept back at a flush: their commands come a period or two later.
COMMAND_LAG = 10
TIMELINE = "sim_time"


class RunRecording:
    """One run's recording, written to ``path``.

    Args:
        path: the ``.rrd`` file (written as the run goes; complete after :meth:`close`).
        robot: the :class:`~motionmesh.robots.registry.RobotDescription` (its URDF and joint order).
        application_id: rerun's application id (the viewer groups recordings by it).
    """

    def __init__(self, path, robot, application_id: str = "motionmesh", flush_every: int = FLUSH_EVERY):
        import rerun as rr
        import rerun.urdf as rru

        self.path = Path(path)
        self.robot = robot
        self.flush_every = int(flush_every)
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(self.path))
        self.rec.log("/", rr.CoordinateFrame("world"), static=True)
        self.rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        urdf = Path(robot.urdf_path)
        self.rec.log_file_from_path(urdf, static=True)
        self.tree = rru.UrdfTree.from_file_path(urdf)
        self.root_link = self.tree.root_link().name
        by_name = {joint.name: joint for joint in self.tree.joints()}
        self._joints = [(k, by_name[name]) for k, name in enumerate(robot.joint_names) if name in by_name]
        self._objects: list[str] = []
        self._states: list = []
        self._commands: dict[int, np.ndarray] = {}
        self._times: dict[int, float] = {}  # seq -> time_s, for the commands answering them
        self._last_mode: str | None = None
        self._last_reason: str | None = None
        self.states_recorded = 0

    # -- static facts ---------------------------------------------------------------------
    def set_meta(self, meta: dict) -> None:
        """The bridge's static facts: its objects (boxes of their points' extent) and obstacles."""
        import rerun as rr

        self._objects = []
        for obj in meta.get("objects", []):
            points = np.asarray(obj["points"], dtype=float).reshape(-1, 3)
            name = str(obj["name"])
            centre, half = (points.max(axis=0) + points.min(axis=0)) / 2, (points.max(axis=0) - points.min(axis=0)) / 2
            self.rec.log(f"/world/objects/{name}", rr.CoordinateFrame(f"object_{name}"),
                         rr.Boxes3D(centers=[centre], half_sizes=[half], colors=[(230, 180, 50)]), static=True)
            self._objects.append(name)
        for k, obstacle in enumerate(meta.get("obstacles", [])):
            centre = np.asarray(obstacle["centre"], dtype=float)
            rotation = np.asarray(obstacle.get("rotation", np.eye(3)), dtype=float).reshape(3, 3)
            from scipy.spatial.transform import Rotation

            self.rec.log(f"/world/obstacles/{k}",
                         rr.Boxes3D(centers=[centre], half_sizes=[obstacle["half_extents"]],
                                    quaternions=[Rotation.from_matrix(rotation).as_quat()], colors=[(140, 100, 60)]),
                         static=True)

    # -- the run ----------------------------------------------------------------------------
    def add_state(self, state) -> None:
        """A measured :class:`~motionmesh.wire.StateMessage` (repeated seqs are dropped)."""
        if self._states and state.seq <= self._states[-1].seq:
            return
        self._states.append(state)
        self._times[int(state.seq)] = float(state.time_s)
        if len(self._states) >= self.flush_every + COMMAND_LAG:
            self.flush(keep=COMMAND_LAG)

    def add_command(self, command) -> None:
        """A :class:`~motionmesh.wire.CommandMessage` (recorded at the time of the state it answers)."""
        self._commands[int(command.seq)] = np.asarray(command.joint_positions, dtype=float).copy()

    def add_telemetry(self, telemetry: dict) -> None:
        """The controller's telemetry: its newest tick's c_cf, compute time and iterations, and
        a text event when its hold reason changes."""
        import rerun as rr

        tick = telemetry.get("tick") or {}
        if "time_s" not in tick:
            return
        self.rec.set_time(TIMELINE, duration=float(tick["time_s"]))
        if tick.get("c_cf") is not None:
            self.rec.log("/controller/c_cf", rr.Scalars(float(tick["c_cf"])))
        self.rec.log("/controller/tick_ms", rr.Scalars(float(tick.get("compute_ms", np.nan))))
        iterations = tick.get("iterations") or [0, 0]
        self.rec.log("/controller/iterations", rr.Scalars([float(v) for v in iterations]))
        reason = tick.get("reason") if tick.get("outcome") == "hold" else None
        if reason != self._last_reason:
            text = f"controller holds: {reason}" if reason else f"controller steps ({tick.get('outcome')})"
            self.rec.log("/events", rr.TextLog(text, level=rr.TextLogLevel.WARN if reason else rr.TextLogLevel.INFO))
            self._last_reason = reason

    def add_status(self, status: dict) -> None:
        """The bridge's status: a text event when its mode changes or it trips."""
        import rerun as rr

        mode = f"{status.get('mode')}" + (f" (tripped: {status['tripped']})" if status.get("tripped") else "")
        if mode != self._last_mode:
            self.rec.set_time(TIMELINE, duration=float(status.get("time_s", 0.0)))
            level = rr.TextLogLevel.WARN if status.get("tripped") or status.get("mode") != "running" else rr.TextLogLevel.INFO
            self.rec.log("/events", rr.TextLog(f"bridge: {mode}", level=level))
            self._last_mode = mode

    def add_series(self, entity: str, times_s, values) -> None:
        """A whole scalar series known at once (``times_s`` (T,) s, ``values`` (T,) or (T, k)),
        sent as one column: what ``reproduce`` has per frame, e.g. c_cf."""
        import rerun as rr

        self.rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(times_s, dtype=float))],
                              columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))

    def flush(self, keep: int = 0) -> None:
        """Send the buffered states (and the commands answering them) as columns, but the
        newest ``keep`` (their commands may still be on the way)."""
        import rerun as rr

        split = max(len(self._states) - keep, 0)
        states, self._states = self._states[:split], self._states[split:]
        if not states:
            return
        times = np.array([s.time_s for s in states], dtype=float)
        index = [rr.TimeColumn(TIMELINE, duration=times)]
        joints = np.array([s.joint_positions for s in states], dtype=float)
        for k, joint in self._joints:
            self.rec.send_columns(f"/transforms/{joint.name}", indexes=index,
                                  columns=joint.compute_transform_columns(joints[:, k], clamp=False))
            self.rec.send_columns(f"/joints/{joint.name}/measured", indexes=index,
                                  columns=rr.Scalars.columns(scalars=joints[:, k]))
        n = len(states)
        self.rec.send_columns("/transforms/base", indexes=index, columns=rr.Transform3D.columns(
            translation=np.array([s.base_position for s in states], dtype=float),
            quaternion=np.array([s.base_quaternion_xyzw for s in states], dtype=float),
            parent_frame=["world"] * n, child_frame=[self.root_link] * n))
        for k, name in enumerate(self._objects):
            poses = np.array([np.asarray(s.object_poses[k], dtype=float) for s in states])
            self.rec.send_columns(f"/transforms/objects/{name}", indexes=index, columns=rr.Transform3D.columns(
                translation=poses[:, :3], quaternion=poses[:, 3:7], parent_frame=["world"] * n,
                child_frame=[f"object_{name}"] * n))
        answered = [s for s in states if int(s.seq) in self._commands]
        if answered:
            commanded = np.array([self._commands.pop(int(s.seq)) for s in answered])
            command_index = [rr.TimeColumn(TIMELINE, duration=[s.time_s for s in answered])]
            for k, joint in self._joints:
                self.rec.send_columns(f"/joints/{joint.name}/commanded", indexes=command_index,
                                      columns=rr.Scalars.columns(scalars=commanded[:, k]))
        newest = int(states[-1].seq)
        self._commands = {seq: c for seq, c in self._commands.items() if seq > newest}  # unanswered ones go
        self.states_recorded += n

    def close(self) -> None:
        """Flush what is buffered and finish the file."""
        self.flush()
        self.rec.flush()
        self.rec.disconnect()
