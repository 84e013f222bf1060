"""A run as a rerun recording (``.rrd``, rerun-sdk's own file sink), built from what the wire
carries: the robot's states, the controller's commands and telemetry, the bridge's status.

The recorder service (``recorder/``) feeds it from Zenoh; nothing here touches the wire, so a
test, ``reproduce`` or a replay can feed it too. It buffers the 200 Hz series, the telemetry's
and status's scalars and the mesh layers, and sends them as columns (``send_columns``) every
:attr:`RunRecording.flush_every` states: one chunk per entity and flush, since rerun's file
index holds a few hundred bytes per chunk until the file closes.

What it holds, on the ``sim_time`` timeline (the states' ``time_s``):

* ``/hrp4/...``: the robot from its URDF (rerun's URDF loader, static), moved by
  ``/transforms/joints`` (each joint's transform, from rerun's ``UrdfJoint``, a row per joint
  naming its frames) and
  ``/transforms/base`` (the measured floating base: frame ``world`` to the URDF's root link);
* ``/world/objects/<name>``: each object from the bridge's meta as a box in its measured pose;
* ``/joints/<limb>/measured`` and ``/joints/<limb>/commanded``: rad, one scalar per joint of
  the limb in each row (``right_arm``, ``left_arm``, ``torso_and_head``, ``right_leg``,
  ``left_leg``), each series named ``<joint> measured`` / ``<joint> commanded``;
* ``/world/mesh/weight`` and ``/world/mesh/error``: the distance mesh of the model the
  controller runs (:meth:`RunRecording.set_model`) on the measured robot and objects, each edge
  a segment coloured by its weight W_t, or by its relative error against d^_t
  (:mod:`motionmesh.recording_mesh`), at ``mesh_rate_hz``; the frame t is the controller's,
  from its telemetry;
* ``/world/balance/com`` (the COM's ground projection, green inside the support polygon, red
  outside) and ``/balance/com_margin`` (m, > 0 inside) per state, ``/world/balance/support``
  (the polygon) whenever it moved a millimetre;
* ``/controller/c_cf``, ``/controller/tick_ms``, ``/controller/iterations``: from telemetry
  (its newest tick, 10 Hz), ``/controller/holds`` (ticks held so far) and
  ``/bridge/commands_rejected`` (by its safety filter, so far) from telemetry and status;
* ``/events``: text (holds and their reasons, the bridge's mode and trips, the model the
  controller runs and each swap, services joining and lost).

A default blueprint (:func:`motionmesh.recording_blueprint.run_blueprint`) goes with it: the 3D
view beside the controller's series, the joints grouped by limb, the events.
"""

from __future__ import annotations

import bisect
import math
from pathlib import Path

import numpy as np

from motionmesh import recording_mesh
from motionmesh.errors import MotionMeshError

#: States buffered before their columns are sent (1 s at 200 Hz).
FLUSH_EVERY = 1000
#: How long a flush waits for rerun to write its columns to the file, s.
FLUSH_WAIT_S = 30.0
#: The newest states kept back at a flush: their commands come a period or two later.
COMMAND_LAG = 10
TIMELINE = "sim_time"
#: Mesh layers per second of robot time (two layers of every edge: the heavy part of a file).
MESH_RATE_HZ = 20.0
#: The mesh edges' radius, m (one for all: a radius per edge was a seventh of each layer).
MESH_RADIUS_M = 0.0012
#: The robot's state rate, Hz (the wire's 5 ms period).
STATE_RATE_HZ = 200.0


#: The largest robot time a recording holds, s (rerun keeps times as int64 nanoseconds).
MAX_TIME_S = 1e9


def _is_robot_time(time_s) -> bool:
    return math.isfinite(time_s) and abs(time_s) <= MAX_TIME_S


def _rows(column, width: int) -> np.ndarray:
    """(rows, width) float values of a rerun component column of one fixed-size vector per row."""
    return np.asarray(column.flatten().flatten().to_numpy(zero_copy_only=False), dtype=float).reshape(-1, width)


def recording_path(out) -> Path:
    """``out`` as a recording to write: a one-line :class:`MotionMeshError` unless it ends in
    ``.rrd`` and its folder exists (the recorder, ``model view``, ``demos view``)."""
    out = Path(out)
    if out.suffix != ".rrd":
        raise MotionMeshError(f"--out {out}: a rerun recording ends in .rrd")
    if not out.parent.is_dir():
        raise MotionMeshError(f"--out {out}: folder {out.parent} does not exist")
    return out


def display_missing() -> bool:
    """No display to open a viewer window on (Linux without DISPLAY or WAYLAND_DISPLAY)."""
    import os
    import sys

    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class RunRecording:
    """One run's recording, written to ``path``.

    Args:
        path: the ``.rrd`` file (written as the run goes; complete after :meth:`close`).
        robot: the :class:`~motionmesh.robots.registry.RobotDescription` (its URDF and joint order).
        application_id: rerun's application id (the viewer groups recordings by it).
        flush_every: states buffered before their columns are sent.
        mesh_rate_hz: mesh layers per second of robot time (at most the state rate).
        blueprint: the layout sent with it (default: a run's,
            :func:`motionmesh.recording_blueprint.run_blueprint`).
        live_url: also stream to the viewer at this gRPC address as the run goes (e.g.
            ``rerun+http://127.0.0.1:9876/proxy``, where ``rerun`` listens by default).
    """

    def __init__(self, path, robot, application_id: str = "motionmesh", flush_every: int = FLUSH_EVERY,
                 mesh_rate_hz: float = MESH_RATE_HZ, blueprint=None, live_url: str | None = None):
        import rerun as rr
        import rerun.urdf as rru

        from motionmesh.kinematics import RobotKinematics
        from motionmesh.recording_blueprint import joint_series_path, joints_by_limb, run_blueprint

        if not 0 < mesh_rate_hz <= STATE_RATE_HZ:
            raise MotionMeshError(f"mesh_rate_hz must be within (0, {STATE_RATE_HZ:g}], got {mesh_rate_hz}")
        self.path = Path(path)
        self.robot = robot
        self.flush_every = int(flush_every)
        self.rec = rr.RecordingStream(application_id)
        if live_url:
            self.rec.set_sinks(rr.FileSink(str(self.path)), rr.GrpcSink(live_url))
        else:
            self.rec.save(str(self.path))
        self.rec.log("/", rr.CoordinateFrame("world"), static=True)
        self.rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # with named frames (the URDF's links), an entity is drawn only in a frame it names
        for entity in ("/world/mesh/weight", "/world/mesh/error", "/world/balance/com", "/world/balance/support"):
            self.rec.log(entity, rr.CoordinateFrame("world"), static=True)
        self.rec.send_blueprint(run_blueprint(robot.joint_names) if blueprint is None else blueprint)
        self._support: np.ndarray | None = None  # the last support polygon logged
        # one entity per limb and kind, a scalar per joint in each row (an entity per joint cost a
        # row id and a time per joint and state: 40 % of a file)
        self._limbs: dict[str, list[int]] = {}
        for limb, names in joints_by_limb(robot.joint_names).items():
            path = joint_series_path(limb)
            self._limbs[path] = [robot.joint_names.index(name) for name in names]
            for kind, width in (("measured", 1.5), ("commanded", 0.75)):
                self.rec.log(f"{path}/{kind}", rr.SeriesLines(names=[f"{name} {kind}" for name in names],
                                                              widths=width), static=True)
        urdf = Path(robot.urdf_path)
        self.rec.log_file_from_path(urdf, static=True)
        self.tree = rru.UrdfTree.from_file_path(urdf)
        self.root_link = self.tree.root_link().name
        by_name = {joint.name: joint for joint in self.tree.joints()}
        self._joints = [(k, by_name[name]) for k, name in enumerate(robot.joint_names) if name in by_name]
        frames = [joint.compute_transform(0.0, clamp=False) for _, joint in self._joints]
        self._joint_parent_frames = [f.parent_frame.as_arrow_array()[0].as_py() for f in frames]
        self._joint_child_frames = [f.child_frame.as_arrow_array()[0].as_py() for f in frames]

        self._objects: list[str] = []
        self._states: list = []
        self._newest_flushed: int | None = None  # the last flushed state's seq
        self._commands: dict[int, np.ndarray] = {}
        self._newest_time = 0.0  # the newest state's time_s, s (an event's time once its state is flushed)
        self._last_mode: str | None = None
        self._last_reason: str | None = None
        self._last_model = ""
        self.states_recorded = 0
        self.mesh_period_s = 1.0 / float(mesh_rate_hz)  # checked above, before the file opened
        self._next_mesh_s = -np.inf
        self._kin = RobotKinematics(robot, ())  # the COM and the soles
        self._object_local: list[np.ndarray] = []  # each object's points in its frame, the meta's order
        self._meshes: dict = {}  # model id -> (MeshColours, kinematics of its robot points)
        self._ticks: list[tuple[float, float, str, str]] = []  # (time_s, frame, phase, model id), in time order
        self.mesh_frames_recorded = 0
        # the telemetry's and status's scalars, per entity: (times, rows), sent as columns at each
        # flush (a row logged on its own is a chunk of its own: rerun's memory grew with their count)
        self._scalars: dict[str, tuple[list[float], list]] = {}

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
            self._object_local.append(points)
        for k, obstacle in enumerate(meta.get("obstacles", [])):
            centre = np.asarray(obstacle["centre"], dtype=float)
            rotation = np.asarray(obstacle.get("rotation", np.eye(3)), dtype=float).reshape(3, 3)
            from scipy.spatial.transform import Rotation

            self.rec.log(f"/world/obstacles/{k}", rr.CoordinateFrame("world"),
                         rr.Boxes3D(centers=[centre], half_sizes=[obstacle["half_extents"]],
                                    quaternions=[Rotation.from_matrix(rotation).as_quat()], colors=[(140, 100, 60)]),
                         static=True)

    def set_model(self, model) -> None:
        """A model the controller may run (its mesh layers are drawn while the telemetry names it)."""
        from motionmesh.kinematics import RobotKinematics

        if model.model_id in self._meshes:
            return
        robot_points = [name for name, kind in zip(model.point_names, model.point_kinds) if kind == "robot"]
        self._meshes[model.model_id] = (recording_mesh.MeshColours(model), RobotKinematics(self.robot, robot_points))

    def add_tick(self, time_s: float, frame: float, phase: str, model_id: str) -> None:
        """Which frame of which model the controller was at, at robot time ``time_s``."""
        if self._ticks and time_s < self._ticks[-1][0]:
            return
        self._ticks.append((float(time_s), float(frame), str(phase), str(model_id or "")))

    # -- the run ----------------------------------------------------------------------------
    @property
    def newest_seq(self) -> int | None:
        """The newest recorded state's seq, or None before any."""
        return self._states[-1].seq if self._states else self._newest_flushed

    def add_state(self, state) -> None:
        """A measured :class:`~motionmesh.wire.StateMessage` (repeated seqs are dropped); a
        ``ValueError`` for one that does not fit the robot or the meta's objects, or whose seq or
        time rerun cannot hold."""
        if self._states and state.seq <= self._states[-1].seq:
            return
        if not 0 <= state.seq < 2**62 or not _is_robot_time(state.time_s):
            raise ValueError(f"a state's seq {state.seq} or time {state.time_s} is no robot's")
        if len(state.joint_positions) != len(self.robot.joint_names) or len(state.object_poses) != len(self._objects):
            raise ValueError(f"a state of {len(state.joint_positions)} joints and {len(state.object_poses)} objects, "
                             f"for {len(self.robot.joint_names)} and {len(self._objects)}")
        self._states.append(state)
        self._newest_time = float(state.time_s)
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
        if tick.get("frame") is not None:
            self.add_tick(float(tick["time_s"]), float(tick["frame"]), str(tick.get("phase", "")),
                          str(tick.get("model_id") or ""))
        time_s = float(tick["time_s"])
        self.rec.set_time(TIMELINE, duration=time_s)
        if tick.get("c_cf") is not None:
            self._add_scalar("/controller/c_cf", time_s, float(tick["c_cf"]))
        self._add_scalar("/controller/tick_ms", time_s, float(tick.get("compute_ms", np.nan)))
        iterations = tick.get("iterations") or [0, 0]
        self._add_scalar("/controller/iterations", time_s, [float(v) for v in iterations])
        holds = telemetry.get("holds")
        if isinstance(holds, dict):
            self._add_scalar("/controller/holds", time_s, float(sum(v for v in holds.values() if isinstance(v, int))))
        model_id = str(tick.get("model_id") or "")
        if model_id and model_id != self._last_model:
            self.rec.log("/events", rr.TextLog(f"controller runs model {model_id[:12]}"
                                               + (f" (was {self._last_model[:12]})" if self._last_model else ""),
                                               level=rr.TextLogLevel.INFO))
            self._last_model = model_id
        reason = tick.get("reason") if tick.get("outcome") == "hold" else None
        if reason != self._last_reason:
            text = f"controller holds: {reason}" if reason else f"controller steps ({tick.get('outcome')})"
            self.rec.log("/events", rr.TextLog(text, level=rr.TextLogLevel.WARN if reason else rr.TextLogLevel.INFO))
            self._last_reason = reason

    def add_status(self, status: dict) -> None:
        """The bridge's status: a text event when its mode changes or it trips."""
        import rerun as rr

        if "commands_rejected" in status:
            self._add_scalar("/bridge/commands_rejected", float(status.get("time_s", 0.0)), float(status["commands_rejected"]))
        mode = f"{status.get('mode')}" + (f" (tripped: {status['tripped']})" if status.get("tripped") else "")
        if mode != self._last_mode:
            self.rec.set_time(TIMELINE, duration=float(status.get("time_s", 0.0)))
            level = rr.TextLogLevel.WARN if status.get("tripped") or status.get("mode") != "running" else rr.TextLogLevel.INFO
            self.rec.log("/events", rr.TextLog(f"bridge: {mode}", level=level))
            self._last_mode = mode

    def add_event(self, text: str, warn: bool = False, time_s: float | None = None) -> None:
        """A text event at robot time ``time_s`` (default: the newest state's)."""
        import rerun as rr

        if time_s is None:
            time_s = self._states[-1].time_s if self._states else self._newest_time
        self.rec.set_time(TIMELINE, duration=float(time_s))
        self.rec.log("/events", rr.TextLog(text, level=rr.TextLogLevel.WARN if warn else rr.TextLogLevel.INFO))

    def _add_scalar(self, entity: str, time_s: float, value) -> None:
        """One row of a telemetry or status series, sent at the next flush; a ``ValueError`` now
        for a time rerun cannot hold (buffered, it would lose the whole flush's column)."""
        if not _is_robot_time(time_s):
            raise ValueError(f"a {entity} row at {time_s} s is at no robot's time")
        times, rows = self._scalars.setdefault(entity, ([], []))
        times.append(time_s)
        rows.append(value)
        if len(times) >= self.flush_every:  # telemetry without states: still bounded
            self._flush_scalars()

    def _flush_scalars(self) -> None:
        """The buffered telemetry and status scalars, a column per entity."""
        scalars, self._scalars = self._scalars, {}
        for entity, (times, rows) in scalars.items():
            try:
                values = np.asarray(rows, dtype=float)
            except ValueError:  # rows of different widths (iterations of another length): one by one
                for time_s, row in zip(times, rows):
                    self.add_series(entity, [time_s], np.atleast_2d(np.asarray(row, dtype=float)))
                continue
            self.add_series(entity, times, values)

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

        self._flush_scalars()
        split = max(len(self._states) - keep, 0)
        states, self._states = self._states[:split], self._states[split:]
        if not states:
            return
        self._newest_flushed = states[-1].seq
        times = np.array([s.time_s for s in states], dtype=float)
        index = [rr.TimeColumn(TIMELINE, duration=times)]
        joints = np.array([s.joint_positions for s in states], dtype=float)
        self._send_joint_transforms(times, joints)
        for path, columns in self._limbs.items():
            self.rec.send_columns(f"{path}/measured", indexes=index, columns=rr.Scalars.columns(scalars=joints[:, columns]))
        n = len(states)
        # each row names its frames: the viewer ties a row without them to no frame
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
            for path, columns in self._limbs.items():
                self.rec.send_columns(f"{path}/commanded", indexes=command_index,
                                      columns=rr.Scalars.columns(scalars=commanded[:, columns]))
        newest = int(states[-1].seq)
        self._commands = {seq: c for seq, c in self._commands.items() if seq > newest}  # unanswered ones go
        self._send_balance(states, index)
        layers = []
        for state in states:
            if state.time_s >= self._next_mesh_s - 1e-9:
                layer = self._mesh_layer(state)
                if layer is not None:
                    layers.append(layer)
                    self._next_mesh_s = state.time_s + self.mesh_period_s
        self._send_mesh(layers)
        self.states_recorded += n
        # the ticks before the newest one at or before the next state drawn are never looked up again
        # (kept, they grew by ten a second of the run)
        oldest = self._states[0].time_s if self._states else states[-1].time_s
        del self._ticks[:max(bisect.bisect_right(self._ticks, (float(oldest), np.inf)) - 1, 0)]
        # until these columns are in the file: rerun's pipeline queues whatever the file cannot take
        # yet, unbounded (a recorder short of CPU grew by 300 MB in 3 minutes); waiting here lets
        # the recorder's own bounded inbox take the backlog instead, and count what it drops
        self.rec.flush(timeout_sec=FLUSH_WAIT_S)

    def _send_joint_transforms(self, times: np.ndarray, joints: np.ndarray) -> None:
        """Every joint's transform (rerun's ``UrdfJoint``) at each state, all on one entity,
        ``/transforms/joints``, a row per joint and state, time-major: each row names its parent
        and child frame, and the viewer resolves frames by name, whatever entity holds them (an
        entity per joint was a chunk per joint and flush)."""
        import rerun as rr

        if not self._joints:
            return
        translations, quaternions = [], []
        for k, joint in self._joints:
            columns = {column.component_descriptor().component: column.as_arrow_array()
                       for column in joint.compute_transform_columns(joints[:, k], clamp=False)}
            translations.append(_rows(columns["Transform3D:translation"], 3))
            quaternions.append(_rows(columns["Transform3D:quaternion"], 4))
        n = len(times)
        self.rec.send_columns("/transforms/joints", indexes=[rr.TimeColumn(TIMELINE, duration=np.repeat(times, len(self._joints)))],
                              columns=rr.Transform3D.columns(
                                  translation=np.stack(translations, axis=1).reshape(-1, 3),
                                  quaternion=np.stack(quaternions, axis=1).reshape(-1, 4),
                                  parent_frame=self._joint_parent_frames * n, child_frame=self._joint_child_frames * n))

    def _configuration(self, state) -> np.ndarray:
        return self._kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions)

    def _send_balance(self, states, index) -> None:
        import rerun as rr

        coms, polygons, polygon_times, margins = [], [], [], []
        for state in states:
            com, polygon, margin = recording_mesh.balance(self._kin, self._configuration(state))
            coms.append([com[0], com[1], 0.0])
            margins.append(margin)
            # the polygon moves only with the feet: logged when a vertex moved 1 mm or more
            if self._support is None or self._support.shape != polygon.shape or \
                    np.abs(self._support - polygon).max() >= 1e-3:
                self._support = polygon
                polygons.append(np.column_stack([np.vstack([polygon, polygon[:1]]), np.zeros(len(polygon) + 1)]))
                polygon_times.append(state.time_s)
        margins = np.array(margins)
        colours = np.where(margins[:, None] >= 0, [[40, 200, 60]], [[230, 40, 40]]).astype(np.uint8)
        self.rec.send_columns("/world/balance/com", indexes=index,
                              columns=rr.Points3D.columns(positions=np.array(coms), colors=colours))
        if polygons:
            self.rec.send_columns("/world/balance/support", indexes=[rr.TimeColumn(TIMELINE, duration=polygon_times)],
                                  columns=rr.LineStrips3D.columns(strips=polygons).partition(lengths=[1] * len(polygons)))
        self.rec.send_columns("/balance/com_margin", indexes=index, columns=rr.Scalars.columns(scalars=margins))

    def tick_at(self, time_s: float):
        """(frame, model id) the controller ran at robot time ``time_s``, or None (no model, not
        started): the newest tick at or before it, its frame carried on at the model's rate
        while the motion runs past its settle."""
        k = bisect.bisect_right(self._ticks, (float(time_s), np.inf)) - 1
        if k < 0:
            return None
        tick_time, frame, phase, model_id = self._ticks[k]
        # the telemetry names a model by the first 16 digits of its id
        model_id = next((full for full in self._meshes if model_id and full.startswith(model_id)), None)
        if model_id is None or phase not in ("running", "paused", "done"):
            return None
        mesh = self._meshes[model_id]
        model = mesh[0].model
        if phase == "running" and frame > 0:
            frame = min(frame + (time_s - tick_time) * model.rate_hz, model.n_frames - 1)
        return frame, model_id

    def _mesh_layer(self, state):
        """(time_s, segments (E, 2, 3) f32, weight colours, error colours) of the model's mesh on
        the measured scene of ``state`` at the controller's frame, or None (no model runs, or the
        scene's objects are not the model's: nothing honest to draw)."""
        tick = self.tick_at(state.time_s)
        if tick is None:
            return None
        frame, model_id = tick
        colours, kin = self._meshes[model_id]
        kin.update(self._configuration(state), jacobians=False)
        points = [kin.point_positions()]
        for local, pose in zip(self._object_local, state.object_poses):
            points.append(recording_mesh.object_world_points(local, pose))
        points = np.concatenate(points)
        if len(points) != colours.model.n_points:
            return None
        segments = recording_mesh.edge_segments(points, colours.model.edges)
        lengths = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)
        # the file's heavy part: rerun stores f32 anyway
        return (float(state.time_s), segments.astype(np.float32), colours.weight_colours(frame),
                colours.error_colours(lengths, frame))

    def _send_mesh(self, layers) -> None:
        """The mesh layers of one flush as columns, a row (all edges) per layer and kind: one
        chunk each per flush (a layer logged on its own was a chunk, and each chunk costs rerun's
        file index memory until the file closes)."""
        import rerun as rr

        if not layers:
            return
        index = [rr.TimeColumn(TIMELINE, duration=[layer[0] for layer in layers])]
        lengths = [len(layer[1]) for layer in layers]
        strips = np.concatenate([layer[1] for layer in layers])
        radii = rr.LineStrips3D.columns(radii=np.full(len(layers), MESH_RADIUS_M, dtype=np.float32))
        for entity, k in (("/world/mesh/weight", 2), ("/world/mesh/error", 3)):
            colours = np.concatenate([layer[k] for layer in layers])
            self.rec.send_columns(entity, indexes=index, columns=[
                *rr.LineStrips3D.columns(strips=strips, colors=colours).partition(lengths=lengths), *radii])
        self.mesh_frames_recorded += len(layers)

    def close(self) -> None:
        """Flush what is buffered and finish the file."""
        self.flush()
        self.rec.flush()
        self.rec.disconnect()
