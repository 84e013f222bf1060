"""Tasks are files: ``--scenario NAME|PATH`` everywhere, any file in configs/scenarios/ a task,
and a task given by path travels by content (in the learning job, in the model), never by path."""

import json
from pathlib import Path

import pytest

import motionmesh.config as config
from motionmesh.config import ConfigError, known_scenarios, load_scenario, use_scenario

BOX = Path(config.__file__).resolve().parent.parent / "configs" / "scenarios" / "box.toml"


def write_task(tmp_path, name="lift_box", **edits) -> Path:
    """The box scenario under another name (``edits``: text replacements)."""
    text = BOX.read_text().replace('name = "box"', f'name = "{name}"')
    for old, new in edits.items():
        text = text.replace(old, new)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_a_scenario_file_given_by_path_is_known_by_its_name_with_its_text(tmp_path, forget_given_files):
    path = write_task(tmp_path)
    assert use_scenario(str(path)) == "lift_box" and "lift_box" in known_scenarios()
    task = load_scenario("lift_box")
    assert task.family == "box" and task.point_names == load_scenario("box").point_names
    assert task.source == path.read_text()
    assert set(known_scenarios()) >= {"box", "clap", "lift_box"}


@pytest.mark.parametrize("edits, said", [
    ({"robot_points": "robot_pionts"}, "unknown key 'robot_pionts'"),
    ({'"pelvis", "chest"': '"pelvis", "belly"'}, "unknown keypoints ['belly']"),
    ({'family = "box"': 'family = "juggle"'}, "family must be one of clap, box"),
    ({'"box_c7"]': '"box_c7", "box_c0"]'}, "a point is listed twice"),
    ({'name = "lift_box"': 'name = "lift box"'}, "name must be 1 to 64 letters, digits"),
    ({'name = "lift_box"': 'name = "box"', "lift a box": "carry a box"}, "as the shipped"),
    ({"robot_points = [": "robot_points = [[["}, "not valid TOML"),
])
def test_a_bad_scenario_file_is_one_line_naming_the_file(tmp_path, forget_given_files, edits, said):
    path = write_task(tmp_path, **edits)
    with pytest.raises(ConfigError) as error:
        use_scenario(str(path))
    message = str(error.value)
    assert said in message and "\n" not in message, message


def test_an_unknown_task_says_which_are_known():
    with pytest.raises(ConfigError, match=r"unknown scenario 'juggle' \(known: box, clap"):
        load_scenario("juggle")
    with pytest.raises(ConfigError, match="scenario file .*missing.toml not found"):
        load_scenario("missing.toml")


def test_a_job_carries_its_task_by_content_and_a_bad_one_is_refused(tmp_path, forget_given_files):
    from learning.service import LearningService
    from motionmesh.errors import MotionMeshError

    demos = tmp_path / "demos"
    demos.mkdir()
    (demos / "a.bvh").write_text("")  # found as a demonstration file: enough for the job's check
    text = write_task(tmp_path).read_text()
    job = LearningService._check_job({"demos": str(demos), "scenario": "lift_box", "scenario_toml": text}, tmp_path)
    assert job["scenario"] == "lift_box" and job["scenario_toml"] == text  # not known to the service: its text is
    for bad, said in (({"scenario": "lift_box"}, "unknown scenario 'lift_box'"),
                      ({"scenario": "other", "scenario_toml": text}, "names its task 'lift_box', not 'other'"),
                      ({"scenario": "lift_box", "scenario_toml": 3}, "must be a scenario file's text"),
                      ({"scenario": "lift_box", "scenario_toml": "x" * 70000}, "at most 65536 bytes"),
                      ({"scenario": "a/b", "scenario_toml": text}, "must be 1 to 64 letters, digits")):
        with pytest.raises(MotionMeshError, match=said):
            LearningService._check_job({"demos": str(demos), **bad}, tmp_path)


@pytest.mark.parametrize("job, said", [
    ({"scenario": "box", "scenario_toml": BOX.read_text().replace("lift a box", "juggle")},
     "as the shipped box.toml with other text"),
    ({"scenario": "deep", "scenario_toml": "robot_points = " + "[" * 600 + "]" * 600}, "nested too deep"),
    ({"scenario": "box", "settings": 3}, "settings must be a table"),
    ({"scenario": "box", "settings": {"n_iter": "5"}}, "n_iter must be a whole number"),
    ({"scenario": "x" * 65, "scenario_toml": "robot_points = ['pelvis']"}, "must be 1 to 64 letters"),
])
def test_a_hostile_job_is_one_line_and_never_replaces_a_shipped_task(tmp_path, job, said):
    from learning.service import LearningService
    from motionmesh.errors import MotionMeshError

    demos = tmp_path / "demos"
    demos.mkdir()
    (demos / "a.bvh").write_text("")
    with pytest.raises(MotionMeshError) as error:
        LearningService._check_job({"demos": str(demos), **job}, tmp_path)
    assert said in str(error.value) and "\n" not in str(error.value)


def test_a_family_fixes_its_object_points_and_a_shipped_file_is_named_after_itself(tmp_path, monkeypatch,
                                                                                    forget_given_files):
    with pytest.raises(ConfigError, match=r"the box family's demonstrations carry the object points \['box_c0'"):
        use_scenario(str(write_task(tmp_path, **{', "box_c7"]': "]"})))
    folder = tmp_path / "configs"
    (folder / "scenarios").mkdir(parents=True)
    (folder / "learning.toml").write_text("")
    (folder / "scenarios" / "lift.toml").write_text(BOX.read_text().replace('name = "box"', 'name = "other"'))
    monkeypatch.setenv("MOTIONMESH_CONFIG_DIR", str(folder))
    with pytest.raises(ConfigError, match="name 'other' must be the file's stem, 'lift'"):
        load_scenario("lift")


SHELF_TASK = '''
[object]
start = [0.34, -0.21, 0.75]
end = [0.34, 0.26, 0.85]
size = [0.18, 0.28, 0.18]

[[furniture]]
name = "table"
centre = [0.51, -0.36, 0.73]
size = [0.50, 0.60, 0.04]

[[furniture]]
name = "shelf"
centre = [0.46, 0.36, 0.83]
size = [0.40, 0.40, 0.04]
'''


def shelf_task(tmp_path) -> Path:
    """A pick-and-place task of one's own: a smaller box (0.18 x 0.28 x 0.18 m, not 0.20 x 0.30 x
    0.20) from a table on the right onto a shelf on the left, 10 cm higher and 5 cm farther out
    than the family's place."""
    path = write_task(tmp_path, name="to_shelf")
    path.write_text(path.read_text() + SHELF_TASK)
    return path


def test_the_generator_puts_the_box_where_the_task_says_and_the_familys_places_are_unchanged(tmp_path,
                                                                                           forget_given_files):
    import numpy as np

    from learning.demos.generate import DEFAULT_BOX_END, DEFAULT_BOX_START, generate_motion
    from motionmesh.config import ObjectPlaces

    task = load_scenario(str(shelf_task(tmp_path)))
    assert task.places.end == (0.34, 0.26, 0.85) and [f.name for f in task.furniture] == ["table", "shelf"]
    moved = generate_motion("box", seed=0, index=1, places=task.places)
    centres, _ = moved.box_pose
    assert centres[-1][2] - 0.09 == pytest.approx(0.85, abs=1e-6)  # its bottom on the shelf
    corners = moved.object_points[0]
    assert np.linalg.norm(corners[1] - corners[0]) == pytest.approx(0.18, abs=0.002)  # its own size, x
    assert np.linalg.norm(corners[2] - corners[0]) == pytest.approx(0.28, abs=0.002)  # y, between the palms
    assert np.abs(centres[-1][:2] - [0.34, 0.26]).max() < 0.02  # the place, within the +-1.5 cm scatter
    family = generate_motion("box", seed=0, index=1)
    explicit = generate_motion("box", seed=0, index=1, places=ObjectPlaces(DEFAULT_BOX_START, DEFAULT_BOX_END))
    np.testing.assert_array_equal(family.channels, explicit.channels)  # the shipped box's motions, exactly
    assert family.box_pose[0][-1][2] == pytest.approx(0.85, abs=1e-6)  # on the 0.75 m table


def test_the_scene_is_the_tasks_furniture_and_a_box_on_none_of_it_is_refused(tmp_path, robot, forget_given_files):
    import numpy as np

    from robot_bridge.scene import Scene, SceneError

    task = load_scenario(str(shelf_task(tmp_path)))
    furniture = tuple((f.centre, tuple(x / 2 for x in f.size)) for f in task.furniture)
    corners = [[0.34 + sx * 0.09, -0.21 + sy * 0.14, 0.75 + sz * 0.18] for sz in (0, 1) for sy in (-1, 1)
               for sx in (-1, 1)]
    scene = Scene.reproduction_box(corners, furniture=furniture, demo_box_size_m=task.places.box_size)
    assert scene.physical_box_size == pytest.approx((0.14, 0.28, 0.18))  # 4 cm shallower, as the family's
    assert np.abs(scene.corner_offsets).max(axis=0) == pytest.approx([0.09, 0.14, 0.09])
    assert [tuple(c) for c, _ in scene.table_slabs()] == [(0.51, -0.36, 0.73), (0.46, 0.36, 0.83)]
    assert len(scene.static_obstacles()) == 2
    scene.check(robot)
    with pytest.raises(SceneError, match="stands on none of the task's furniture"):
        Scene.reproduction_box(corners, object_offset=(0.0, 0.0, 0.1), furniture=furniture).check(robot)
    from robot_bridge.scene import REPRODUCTION_BOX_SIZE_M

    assert Scene.reproduction_box(corners).physical_box_size == REPRODUCTION_BOX_SIZE_M  # the family's box


def test_the_simulated_box_takes_the_tasks_mass_and_friction(tmp_path, robot, box_model, forget_given_files):
    from dataclasses import replace

    from robot_bridge.service import simulated_scene

    path = write_task(tmp_path, name="heavy_box")
    path.write_text(path.read_text() + "\n[object]\nmass_kg = 1.5\nfriction = 0.6\n")
    model = replace(box_model, scenario="heavy_box", metadata={**box_model.metadata, "scenario_toml": path.read_text()})
    scene = simulated_scene(model, robot)
    assert (scene.box_mass_kg, scene.box_friction) == (1.5, 0.6)
    assert (simulated_scene(box_model, robot).box_mass_kg, simulated_scene(box_model, robot).box_friction) == (0.5, 1.0)
    anvil = write_task(tmp_path, name="anvil")
    anvil.write_text(anvil.read_text() + "\n[object]\nmass_kg = 50\n")
    with pytest.raises(ConfigError, match="mass_kg must be within"):
        use_scenario(str(anvil))


def test_a_pick_and_place_task_of_ones_own_is_generated_learned_and_carried_onto_its_shelf(tmp_path,
                                                                                         forget_given_files):
    """Issue 23's task of one's own: a scenario file that is not in the repository, with new
    places, a new box size and a shelf, through ``demos generate`` and ``up --lockstep`` (whose
    learning service learns it from the job, which carries the file by content) with no code
    change."""
    from motionmesh.app.cli import main
    from motionmesh.model_artifact import load_model
    from tests.test_services import _free_endpoint

    path = shelf_task(tmp_path)
    assert main(["demos", "generate", "--scenario", str(path), "--count", "5", "--out", str(tmp_path / "demos"),
                 "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "demos").glob("*.bvh"))[0] == "to_shelf_001.bvh"
    out = tmp_path / "run"
    assert main(["up", "--scenario", str(path), "--demos", str(tmp_path / "demos"), "--lockstep", "--out", str(out),
                 "--endpoint", _free_endpoint(), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["scenario"] == "to_shelf"
    # learned by a service that never saw the file: the job carried its text, and so does the
    # model, from which the bridge built the scene
    model = load_model(next((out / "models").rglob("*.mmm")))
    assert model.scenario == "to_shelf" and model.metadata["scenario_toml"] == path.read_text()
    task = summary["task"]
    assert task["object_lifted_m"] > 0.15 and not task["object_dropped"]  # lifted above the shelf, not dropped
    assert task["object_final_error_m"] < 0.05  # and it rests on the shelf, within 5 cm of its planned place
    assert summary["fell"] is False


CLAP = BOX.parent / "clap.toml"
#: A seat of one's own for HRP-4 seated: 2 cm lower and 4 cm shallower than the fitted one.
STOOL = "\n[seat]\ncentre = [-0.26, 0.0, 0.17]\nsize = [0.22, 0.30, 0.34]\n"


def clap_on_a_stool(tmp_path, seat=STOOL) -> Path:
    path = tmp_path / "clap_on_a_stool.toml"
    path.write_text(CLAP.read_text().replace('name = "clap"', 'name = "clap_on_a_stool"') + seat)
    return path


@pytest.mark.parametrize("seat, said", [
    ("\n[seat]\ncentre = [-0.26, 0.0, 0.17]\n", "[seat]: needs both centre and size"),
    ("\n[seat]\ncentre = [-0.26, 0.0, 0.10]\nsize = [0.22, 0.30, 0.34]\n", "the seat reaches 7 cm below the floor"),
    ("\n[seat]\ncentre = [-0.26, 0.0, 0.17]\nsize = [0.22, 0.0, 0.34]\n", "size must be three extents > 0"),
    ("\n[seat]\ncentre = [-0.26, 0.0]\nsize = [0.22, 0.30, 0.34]\n", "[seat] centre must be [x, y, z]"),
    ("\n[seat]\ncentre = [-0.26, 0.0, 0.17]\nsize = [0.22, 0.30, 0.34]\nheight = 1\n", "[seat]: unknown key 'height'"),
])
def test_a_seat_the_file_cannot_place_is_one_line(tmp_path, seat, said):
    path = clap_on_a_stool(tmp_path, seat)
    with pytest.raises(ConfigError) as error:
        load_scenario(str(path))
    assert str(error.value).startswith(f"{path}: ") and said in str(error.value) and "\n" not in str(error.value)


def test_a_seat_is_for_a_task_without_objects(tmp_path):
    path = write_task(tmp_path, name="seated_box")
    path.write_text(path.read_text() + STOOL)
    with pytest.raises(ConfigError, match=r"\[seat\] is for a task without objects"):
        load_scenario(str(path))


def test_the_seated_scene_stands_on_the_tasks_seat_and_one_in_the_robot_is_refused(tmp_path, robot):
    """The bridge builds the file's seat where it says, and refuses, before anything moves, one
    that reaches into the seated robot (here 15 cm forward: through its shanks)."""
    import numpy as np
    import pybullet as p

    from robot_bridge.pybullet_backend import PyBulletBackend
    from robot_bridge.scene import Scene, SceneError

    seat = load_scenario(str(clap_on_a_stool(tmp_path))).seat
    assert seat.given and seat.centre == (-0.26, 0.0, 0.17)
    scene = Scene.sitting((seat.centre, np.asarray(seat.size) / 2))
    scene.check(robot)
    with PyBulletBackend(robot, scene) as backend:
        lo, hi = p.getAABB(backend.scene_instance.seat_body, physicsClientId=backend.client_id)
        np.testing.assert_allclose((np.add(lo, hi) / 2, np.subtract(hi, lo)), (seat.centre, seat.size), atol=0.005)
    with PyBulletBackend(robot, Scene.sitting()) as backend:  # the fitted one: another box
        lo, hi = p.getAABB(backend.scene_instance.seat_body, physicsClientId=backend.client_id)
        assert abs((lo[2] + hi[2]) / 2 - 0.17) > 0.01
    forward = Scene.sitting(((seat.centre[0] + 0.15, 0.0, seat.centre[2]), np.asarray(seat.size) / 2))
    with pytest.raises(SceneError) as error:
        forward.check(robot)
    assert "the task's seat reaches" in str(error.value) and "into the seated robot's" in str(error.value)
