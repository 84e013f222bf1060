"""Run recordings (``motionmesh.recording``), read back with rerun's own reader."""

import numpy as np
import pytest

from motionmesh.recording import RunRecording
from motionmesh.wire import CommandMessage, StateMessage

BOX_POINTS = [[x, y, z] for x in (-0.1, 0.1) for y in (-0.08, 0.08) for z in (-0.05, 0.05)]


TIMELINES = ("sim_time", "model_time")


def read_recording(path, truncated: bool = False) -> dict:
    """{entity path: {column name: values over all its chunks' rows, in time order}} (static and
    temporal chunks alike), from ``rerun.chunk.RrdReader``. ``truncated``: a file without rerun's
    footer (its recorder killed), scanned whole."""
    import warnings

    import rerun.chunk as chunk

    out: dict = {}
    if truncated:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="RRD file has no footer")
            chunks = chunk.RrdReader(str(path)).stream().collect().stream()
    else:
        chunks = chunk.RrdReader(str(path)).store().stream()
    for piece in chunks:
        batch = piece.to_record_batch()
        columns = out.setdefault(piece.entity_path, {})
        for name in batch.schema.names:
            if ":" in name or name in TIMELINES:  # the components, and our timelines
                columns.setdefault(name, []).extend(batch.column(name).to_pylist())
    for columns in out.values():  # chunks may arrive out of time order
        timeline = next((t for t in TIMELINES if t in columns), None)
        if timeline is not None:
            order = np.argsort([t.total_seconds() if hasattr(t, "total_seconds") else t for t in columns[timeline]],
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
    leg = [n for n in robot.joint_names if n.startswith("R_") and any(w in n for w in ("HIP", "KNEE", "ANKLE"))]
    names = data["/joints/right_leg/measured"]["SeriesLines:names"][0]
    assert names == [f"{n} measured" for n in leg]  # the right leg's six, in the robot's order
    measured = np.array(data["/joints/right_leg/measured"]["Scalars:scalars"])
    np.testing.assert_allclose(measured[:, leg.index("R_KNEE_P")], [s.joint_positions[knee] for s in states])
    # every joint's transform on one entity, a row per joint and state naming its frames: the
    # knee's rows turn it by the measured angle about its axis (rerun's UrdfJoint)
    transforms = data["/transforms/joints"]
    child = np.ravel(transforms["Transform3D:child_frame"])
    assert len(child) == 300 * len(set(child)) and "R_KNEE_P_LINK" in child
    knee_quaternions = np.asarray(transforms["Transform3D:quaternion"], dtype=float).reshape(-1, 4)[child == "R_KNEE_P_LINK"]
    angles = [s.joint_positions[knee] for s in states]
    np.testing.assert_allclose(np.abs(knee_quaternions[:, 1]), np.abs(np.sin(np.asarray(angles) / 2)), atol=1e-6)
    base = np.array(data["/transforms/base"]["Transform3D:translation"]).reshape(-1, 3)
    np.testing.assert_allclose(base[:, 2], [s.base_position[2] for s in states])
    assert set(np.ravel(data["/transforms/base"]["Transform3D:child_frame"])) == {"WAIST_LINK"}
    # every command that came, at the time of the state it answers
    commanded = np.array(data["/joints/right_leg/commanded"]["Scalars:scalars"])
    np.testing.assert_allclose(commanded[:, leg.index("R_KNEE_P")], [c.joint_positions[knee] for c in commands])
    shoulder = robot.joint_names.index("L_SHOULDER_P")
    left_arm = np.array(data["/joints/left_arm/measured"]["Scalars:scalars"])
    np.testing.assert_allclose(left_arm[:, 0], [s.joint_positions[shoulder] for s in states])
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


def test_mesh_colours_put_a_known_weight_and_a_known_error_where_the_maps_say():
    from types import SimpleNamespace

    import matplotlib

    from motionmesh.recording_mesh import ERROR_FULL_SCALE, FIXED_EDGE_COLOUR, MeshColours

    weights = np.array([[1.0, 10.0, 100.0, 5.0], [1000.0, 10.0, 1.0, 5.0]])
    model = SimpleNamespace(edge_fixed=np.array([False, False, False, True]), weights=weights, n_frames=2,
                            prototype=np.array([[0.5, 0.2, 0.005, 0.3]] * 2))
    colours = MeshColours(model)
    assert colours.log_range == (0.0, 3.0)  # over the free edges' weights of every frame
    viridis = (np.asarray(matplotlib.colormaps["viridis"]([0.0, 1 / 3, 2 / 3, 1.0]))[:, :3] * 255).round()
    np.testing.assert_array_equal(colours.weight_colours(0)[:3], viridis[[0, 1, 2]])
    np.testing.assert_array_equal(colours.weight_colours(1.4)[0], viridis[3])  # frame 1.4 is frame 1
    np.testing.assert_array_equal(colours.weight_colours(0)[3], FIXED_EDGE_COLOUR)
    # errors: exact, 10 % (half scale) and a 1 mm miss on a 5 mm distance (the floor: 10 %)
    lengths = np.array([0.5, 0.22, 0.006, 0.3])
    np.testing.assert_allclose(colours.relative_errors(lengths, 0)[:3], [0.0, 0.1, 0.1])
    ramp = (np.asarray(matplotlib.colormaps["RdYlGn_r"]([0.0, 0.1 / ERROR_FULL_SCALE]))[:, :3] * 255).round()
    np.testing.assert_allclose(colours.error_colours(lengths, 0)[:3], ramp[[0, 1, 1]], atol=1)  # 0.1 within float
    assert colours.error_colours(lengths * 3, 0)[0].tolist() == \
        (np.asarray(matplotlib.colormaps["RdYlGn_r"](1.0))[:3] * 255).round().tolist()  # beyond full scale: red


@pytest.fixture(scope="module")
def mesh_recording(box_model, tmp_path_factory):
    """A recording of the box model's mesh on the robot standing in half-sitting with the box at
    the model's first frame, 2 s at 200 Hz, the controller running from 0.5 s on."""
    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import half_sitting_configuration, load_robot
    from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ())
    q = half_sitting_configuration(robot, kin.model)
    centre, quat = box_pose_from_corners(box_model.object_trajectory[0], level=False)
    path = tmp_path_factory.mktemp("mesh") / "run.rrd"
    recording = RunRecording(path, robot)
    recording.set_meta({"objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}]})
    recording.set_model(box_model)
    for seq in range(400):
        t = seq * 0.005
        if seq % 20 == 0:  # telemetry at 10 Hz: frames advance at the model's rate once running
            frame = max(t - 0.5, 0.0) * box_model.rate_hz
            recording.add_telemetry({"tick": {"time_s": t, "frame": frame, "phase": "running" if t >= 0.5 else "idle",
                                              "model_id": box_model.model_id, "c_cf": 0.1, "compute_ms": 0.5}})
        recording.add_state(StateMessage(seq, t, kin.joint_angles(q), np.zeros(kin.n_joints), q[:3], q[3:7],
                                         np.concatenate([centre, quat])[None], False))
    recording.close()
    return path, read_recording(path), recording


def test_the_mesh_layers_draw_every_edge_at_20_hz_once_the_controller_runs(box_model, mesh_recording):
    import matplotlib

    _, data, recording = mesh_recording
    weight, error = data["/world/mesh/weight"], data["/world/mesh/error"]
    times = [t.total_seconds() for t in weight["sim_time"]]
    assert len(times) == 30 and times[0] == pytest.approx(0.5)  # 1.5 s at 20 Hz, from the start on
    np.testing.assert_allclose(np.diff(times), 0.05)
    assert recording.mesh_frames_recorded == 30 and len(error["sim_time"]) == 30
    assert all(len(strips) == box_model.n_edges for strips in weight["LineStrips3D:strips"])
    # at the row of robot time 1.0 s the controller is at frame 100: read each free edge's colour
    # back to its place on viridis; it rises with the edge's weight, and sits where the weight
    # sits on the log scale of the model's free weights; fixed edges are grey
    row = times.index(pytest.approx(1.0))
    free = ~np.asarray(box_model.edge_fixed, dtype=bool)
    w = box_model.weights[100][free]
    packed = np.asarray(weight["LineStrips3D:colors"][row], dtype=np.int64)  # rerun packs RGBA in a u32
    rgb = np.stack([packed >> 24 & 255, packed >> 16 & 255, packed >> 8 & 255], axis=1)
    lut = np.asarray(matplotlib.colormaps["viridis"](np.linspace(0, 1, 1001)))[:, :3] * 255
    place = np.argmin(((rgb[free][:, None, :] - lut[None]) ** 2).sum(axis=2), axis=1) / 1000
    all_free = box_model.weights[:, free]
    lo, hi = np.log10(all_free[all_free > 0].min()), np.log10(all_free.max())
    np.testing.assert_allclose(place, (np.log10(w) - lo) / (hi - lo), atol=0.01)
    assert np.all(np.diff(place[np.argsort(w)]) >= -0.005)
    assert np.all(rgb[~free] == 110)
    # each strip joins two points 'edge' names: its length is the distance between them
    strips = np.asarray(weight["LineStrips3D:strips"][row], dtype=float)
    assert strips.shape == (box_model.n_edges, 2, 3)
    box = np.array(data["/transforms/objects/box"]["Transform3D:translation"]).reshape(-1, 3)[0]
    corner_edge = next(k for k, (i, j) in enumerate(box_model.edges)
                       if box_model.point_kinds[i] == box_model.point_kinds[j] == "object")
    assert np.linalg.norm(strips[corner_edge].mean(axis=0) - box) < 0.2  # a box edge sits on the box


def test_the_run_series_reach_the_file_in_a_chunk_per_entity_and_flush(box_model, tmp_path, monkeypatch):
    """rerun's file index holds each chunk until the file closes: the telemetry, the status and the
    mesh layers go as columns with the states (on main each logged row was a chunk of its own
    under rerun's batcher, 5 a second per entity: a long run's recorder grew by 5.7 MB a minute).
    Here rerun's batcher makes every logged row a chunk, as it would if they came slowly."""
    import collections

    import rerun.chunk as chunk

    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import half_sitting_configuration, load_robot
    from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

    monkeypatch.setenv("RERUN_FLUSH_NUM_ROWS", "1")
    robot = load_robot("hrp4")
    kin = RobotKinematics(robot, ())
    q = half_sitting_configuration(robot, kin.model)
    centre, quat = box_pose_from_corners(box_model.object_trajectory[0], level=False)
    path = tmp_path / "run.rrd"
    recording = RunRecording(path, robot)
    recording.set_meta({"objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}]})
    recording.set_model(box_model)
    for seq in range(2400):  # 12 s: flushes at 1010 and 2010 states, and at the close
        t = seq * 0.005
        if seq % 20 == 0:
            recording.add_telemetry({"tick": {"time_s": t, "frame": t * box_model.rate_hz, "phase": "running",
                                              "model_id": box_model.model_id, "c_cf": 0.1, "compute_ms": 0.5,
                                              "iterations": [2, 3]}, "holds": {"no model": 1}})
            recording.add_status({"mode": "running", "time_s": t, "commands_rejected": seq // 100})
        recording.add_state(StateMessage(seq, t, kin.joint_angles(q), np.zeros(kin.n_joints), q[:3], q[3:7],
                                         np.concatenate([centre, quat])[None], False))
    recording.close()
    chunks = collections.Counter(piece.entity_path for piece in chunk.RrdReader(str(path)).stream())
    for entity in ("/controller/c_cf", "/controller/tick_ms", "/controller/iterations", "/controller/holds",
                   "/bridge/commands_rejected", "/world/mesh/weight", "/world/mesh/error", "/transforms/base",
                   "/transforms/joints"):
        assert chunks[entity] <= 3 + entity.startswith("/world/"), chunks  # and /world/...'s static frame
    data = read_recording(path)
    assert len(data["/controller/c_cf"]["sim_time"]) == 120 and len(data["/world/mesh/weight"]["sim_time"]) == 240
    np.testing.assert_allclose(_scalars(data["/bridge/commands_rejected"]["Scalars:scalars"]), np.arange(0, 2400, 20) // 100)
    assert np.asarray(data["/controller/iterations"]["Scalars:scalars"], dtype=float).reshape(-1, 2).tolist()[0] == [2, 3]
    assert np.allclose(np.ravel(data["/world/mesh/error"]["LineStrips3D:radii"]), 0.0012)


def test_the_com_and_its_support_polygon_are_recorded_per_state(mesh_recording):
    _, data, _ = mesh_recording
    com = np.array(data["/world/balance/com"]["Points3D:positions"]).reshape(-1, 3)
    assert com.shape == (400, 3) and np.all(com[:, 2] == 0)  # on the ground
    polygon = np.asarray(data["/world/balance/support"]["LineStrips3D:strips"][0][0], dtype=float)
    assert 4 <= len(polygon) <= 9 and np.allclose(polygon[0], polygon[-1]) and np.allclose(polygon[:, 2], 0)
    lo, hi = polygon[:, :2].min(axis=0), polygon[:, :2].max(axis=0)
    assert np.all((lo < com[0, :2]) & (com[0, :2] < hi))  # half-sitting: the COM over the feet
    margin = _scalars(data["/balance/com_margin"]["Scalars:scalars"])
    assert len(margin) == 400 and np.all(margin > 0.01)


def test_a_recording_carries_its_blueprint_and_rerun_verifies_it(mesh_recording):
    import subprocess
    import sys
    from pathlib import Path

    path, data, _ = mesh_recording
    rerun = Path(sys.executable).parent / "rerun"
    proc = subprocess.run([str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120,
                          env={"RERUN_ANALYTICS": "0", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0 and "verified without error" in proc.stdout + proc.stderr, proc.stderr
    # the default layout travels in the file: its views, by the names a user sees
    assert set(blueprint_view_names(path)) == {
        "distance mesh: weight W_t (dark low, yellow high)", "distance mesh: relative error vs d^_t (green 0, red 20 %)",
        "c_cf (eq. 6)", "ticks held, commands rejected (so far)", "tick time, ms", "solver iterations", "COM margin in the support polygon, m",
        "events", *(f"{limb}: commanded vs measured, rad"
                    for limb in ("right arm", "left arm", "torso and head", "right leg", "left leg"))}


def blueprint_view_names(path) -> list[str]:
    """The names of the views in a recording's blueprint store (rerun's reader)."""
    import rerun.chunk as chunk

    reader = chunk.RrdReader(str(path))
    names = []
    for store in reader.blueprints():
        for piece in reader.store(store=store).stream():
            batch = piece.to_record_batch()
            for column in batch.schema.names:
                if column.endswith(":display_name"):
                    names.extend(v[0] if isinstance(v, list) else v for v in batch.column(column).to_pylist() if v)
    return names



def _vulkan_driver() -> str | None:
    """Why a headless viewer cannot render here, or None (a Vulkan ICD, e.g. mesa's lavapipe)."""
    import glob

    if not any(glob.glob(f"{d}/*.json") for d in ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d")):
        return "no Vulkan driver (install mesa-vulkan-drivers for lavapipe)"
    return None


def headless_viewer(port: int):
    """rerun's viewer (the binary rerun-sdk installs) run headless, listening on ``port``."""
    import sys
    from pathlib import Path

    import rerun as rr

    return rr.Viewer.spawn(headless=True, port=port, hide_welcome_screen=True,
                           executable_path=str(Path(sys.executable).parent / "rerun"))


def light_grey_pixels(png) -> int:
    """Pixels of a screenshot in the robot's light grey (bright, without hue)."""
    import matplotlib.image

    image = matplotlib.image.imread(png)[..., :3]
    return int(np.sum((image.min(axis=2) > 0.6) & (image.max(axis=2) - image.min(axis=2) < 0.1)))


def screenshot_at(viewer, time_s: float, out, timeout_s: float = 60.0) -> None:
    """A screenshot of the viewer's active recording at robot time ``time_s``, once the viewer
    says its data reach that time and nothing is loading (at most ``timeout_s``: a loaded
    machine's viewer takes seconds more than an idle one's)."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = viewer.get_state()
        ends = [t.end for r in state.recordings if r.store_id == state.active_recording
                for t in r.timelines if t.name == "sim_time"]
        if ends and ends[0] is not None and ends[0] >= time_s * 1e9 and not state.loading and state.views:
            break
        time.sleep(0.2)
    viewer.set_time("sim_time", duration=time_s, play_state="paused")
    time.sleep(0.5)  # the cursor's move reaches the views before the screenshot's paint
    viewer.save_screenshot(str(out))


def render(path, time_s: float, out, port: int):
    """A screenshot of a recording at robot time ``time_s``, from rerun's viewer run headless."""
    viewer = headless_viewer(port)
    try:
        viewer.open([str(path)])
        screenshot_at(viewer, time_s, out)
    finally:
        viewer.quit()


@pytest.mark.skipif(_vulkan_driver() is not None, reason=_vulkan_driver() or "")
def test_the_viewer_renders_the_mesh_once_the_controller_runs(mesh_recording, tmp_path):
    """Rendered headless, the weight view shows the distance mesh in colour at 1 s (the controller
    running) and only the grey robot and the scene at 0.2 s, before it starts."""
    import matplotlib.image

    from tests.test_services import _free_endpoint

    path, _, _ = mesh_recording
    port = int(_free_endpoint().rsplit(":", 1)[1])
    images = {}
    for t in (0.2, 1.0):
        render(path, t, tmp_path / f"at_{t}.png", port)
        images[t] = matplotlib.image.imread(tmp_path / f"at_{t}.png")[..., :3]
    before, running = images[0.2], images[1.0]
    assert running.shape[0] >= 700 and running.shape == before.shape
    top_left = (slice(40, running.shape[0] // 2), slice(0, int(running.shape[1] * 0.58)))  # the weight view

    def coloured(image):  # pixels with a clear hue: the mesh's colours, the box, the tables
        pixels = image[top_left]
        return int(np.sum(pixels.max(axis=2) - pixels.min(axis=2) > 0.3))

    assert coloured(running) > coloured(before) + 2000, (coloured(before), coloured(running))


@pytest.mark.skipif(_vulkan_driver() is not None, reason=_vulkan_driver() or "")
def test_the_viewer_poses_the_robot_by_its_measured_joints(robot, tmp_path):
    """All joints' transforms ride on one entity, each row naming its frames: rendered headless,
    the robot's arms are where the states put them (a shoulder raised from 1 s on moves
    thousands of pixels of the 3D view; with the joints' rows left out, nothing there moves)."""
    import matplotlib.image

    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import half_sitting_configuration
    from tests.test_services import _free_endpoint

    kin = RobotKinematics(robot, ())
    q = half_sitting_configuration(robot, kin.model)
    path = tmp_path / "run.rrd"
    recording = RunRecording(path, robot)
    for seq in range(400):
        joints = kin.joint_angles(q).copy()
        if seq >= 200:
            joints[robot.joint_names.index("R_SHOULDER_P")] = -1.5
            joints[robot.joint_names.index("L_SHOULDER_R")] = 1.2
        recording.add_state(StateMessage(seq, seq * 0.005, joints, np.zeros(kin.n_joints), q[:3], q[3:7],
                                         np.zeros((0, 7)), False))
    recording.close()
    images = {}
    for t in (0.5, 1.5):
        render(path, t, tmp_path / f"at_{t}.png", int(_free_endpoint().rsplit(":", 1)[1]))
        images[t] = matplotlib.image.imread(tmp_path / f"at_{t}.png")[..., :3]
    view = (slice(40, images[0.5].shape[0] // 2), slice(0, int(images[0.5].shape[1] * 0.58)))
    moved = int(np.sum(np.abs(images[1.5][view] - images[0.5][view]).sum(axis=2) > 0.1))
    assert moved > 3000, moved


@pytest.mark.skipif(_vulkan_driver() is not None, reason=_vulkan_driver() or "")
def test_a_recording_streams_live_to_a_viewer_beside_its_file(box_model, robot, tmp_path):
    """``live_url``: the same recording reaches a running viewer (headless here) as it is written."""
    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import half_sitting_configuration
    from tests.test_services import _free_endpoint

    port = int(_free_endpoint().rsplit(":", 1)[1])
    viewer = headless_viewer(port)
    try:
        kin = RobotKinematics(robot, ())
        q = half_sitting_configuration(robot, kin.model)
        recording = RunRecording(tmp_path / "run.rrd", robot, live_url=f"rerun+http://127.0.0.1:{port}/proxy")
        for seq in range(100):
            recording.add_state(StateMessage(seq, seq * 0.005, kin.joint_angles(q), np.zeros(kin.n_joints), q[:3],
                                             q[3:7], np.zeros((0, 7)), False))
        recording.close()
        screenshot_at(viewer, 0.4, tmp_path / "live.png")
    finally:
        viewer.quit()
    assert len(read_recording(tmp_path / "run.rrd")["/world/balance/com"]["Points3D:positions"]) == 100  # the file too
    robot_pixels = light_grey_pixels(tmp_path / "live.png")
    assert robot_pixels > 3000, robot_pixels  # the robot stands in the viewer: the stream arrived


def test_the_recorder_counts_messages_it_cannot_record_and_goes_on(robot, tmp_path):
    """Any Zenoh peer may publish on the endpoint: a message whose fields are wrong is counted
    and dropped, never fatal to the recorder."""
    from motionmesh.wire import encode_json, encode_state
    from recorder.service import RecorderService

    service = RecorderService(tmp_path / "run.rrd")
    service.recording = RunRecording(service.out, robot)
    service.recording.set_meta({"objects": [{"name": "box", "points": BOX_POINTS}]})
    n = len(robot.joint_names)
    good = StateMessage(0, 0.0, np.zeros(n), np.zeros(n), [0, 0, 0.75], [0, 0, 0, 1.0], np.array([[0.4, 0, 0.85, 0, 0, 0, 1.0]]),
                        False)
    no_box = StateMessage(1, 0.005, np.zeros(n), np.zeros(n), [0, 0, 0.75], [0, 0, 0, 1.0], np.zeros((0, 7)), False)
    for kind, data in (("status", encode_json({"mode": "running", "time_s": "soon"})),
                       ("telemetry", encode_json({"tick": {"time_s": 0.1, "iterations": 3}})),
                       ("telemetry", encode_json({"tick": {"time_s": None}})),
                       ("state", encode_state(no_box)),
                       ("model", b"not a model")):
        service._take(kind, data)
    assert service.bad_messages == 5
    service._take("state", encode_state(good))
    assert service.bad_messages == 5
    service.recording.close()
    assert len(read_recording(service.out)["/transforms/base"]["Transform3D:translation"]) == 1


def test_one_hostile_message_of_each_kind_is_counted_and_the_recorder_goes_on(robot, tmp_path):
    """Each of these ended the recorder on main: telemetry whose tick is a list (AttributeError),
    JSON nested past the parser's recursion (RecursionError), a state of seq 2^64 - 1 (rerun
    cannot hold it: the file was lost at close), then a state that jumps far ahead (every later
    state would be dropped as old). Now each is counted by kind, and the run's states record."""
    from motionmesh.wire import encode_json, encode_state
    from recorder.service import RecorderService

    service = RecorderService(tmp_path / "run.rrd")
    service.recording = RunRecording(service.out, robot)
    service.recording.set_meta({"objects": []})
    n = len(robot.joint_names)

    def state(seq):
        return StateMessage(seq, seq * 0.005, np.zeros(n), np.zeros(n), [0, 0, 0.75], [0, 0, 0, 1.0], np.zeros((0, 7)))

    service._take("state", encode_state(state(0)))
    for kind, data in (("telemetry", encode_json({"tick": ["time_s"]})),
                       ("status", b'{"schema": 1, "mode": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"),
                       ("telemetry", b"[" * 100_000),
                       ("state", encode_state(state(2**64 - 1))),
                       ("state", encode_state(state(10**9)))):
        service._take(kind, data)
    assert service.bad_messages == 5, service.faults
    assert service.faults["telemetry: AttributeError"] == 1 and service.faults["state: ValueError"] == 2
    for seq in range(1, 4):
        service._take("state", encode_state(state(seq)))
    service.recording.close()
    assert len(read_recording(service.out)["/transforms/base"]["Transform3D:translation"]) == 4
