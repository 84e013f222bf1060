"""The inputs this project takes from files and peers, fuzzed (seeded, bounded): scenario files, the
learning service's jobs, the bridge's meta and the commands up's recorder hears. Each mutation is
refused with our one-line error (and counted where a service takes it), or taken; none raises
anything else, so none can end a service."""

import collections
import json
import random
import string
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import zenoh

from motionmesh.errors import MotionMeshError

BOX = (Path(__file__).resolve().parent.parent / "configs" / "scenarios" / "box.toml").read_text()
SHELF = BOX.replace('name = "box"', 'name = "fuzzed"') + (
    '\n[object]\nstart = [0.34, -0.21, 0.75]\nend = [0.34, 0.26, 0.85]\nsize = [0.18, 0.28, 0.18]\n'
    '[[furniture]]\nname = "shelf"\ncentre = [0.46, 0.36, 0.83]\nsize = [0.40, 0.40, 0.04]\n')
ODD = ["", "0", "-1", "1e309", "nan", "[]", "[[[[[[", "{}", '"x"', "true", "3.5", "[1, 2]", "[1, 2, 3, 4]",
       '["a", "b", "c"]', "9" * 400]


def _mutate_text(rng: random.Random, text: str) -> str:
    """One mutation of a TOML text: a value replaced, a line dropped or doubled, a cut, bytes changed."""
    lines = text.splitlines()
    kind = rng.randrange(5)
    k = rng.randrange(len(lines))
    if kind == 0 and "=" in lines[k]:
        lines[k] = lines[k].split("=")[0] + "= " + rng.choice(ODD)
    elif kind == 1:
        del lines[k]
    elif kind == 2:
        lines.insert(k, lines[k])
    elif kind == 3:
        return text[: rng.randrange(len(text))]
    else:
        chars = list(text)
        for _ in range(rng.randrange(1, 6)):
            chars[rng.randrange(len(chars))] = rng.choice(string.printable)
        return "".join(chars)
    return "\n".join(lines)


def test_a_mutated_scenario_file_is_taken_or_refused_in_one_line():
    from motionmesh.config import scenario_from_text

    rng, refused = random.Random(0), 0
    for _ in range(400):
        text = _mutate_text(rng, rng.choice([BOX, SHELF]))
        try:
            scenario_from_text(text, "fuzzed.toml", "fuzzed")
        except MotionMeshError as exc:
            refused += 1
            assert "\n" not in str(exc)
    assert refused > 100  # the mutations reach the checks, not only comments


def _job(rng: random.Random, demos: str) -> dict:
    job = {"demos": demos, "scenario": "fuzzed", "scenario_toml": SHELF, "robot": "hrp4", "settings": {"n_iter": 5}}
    for _ in range(rng.randrange(1, 4)):
        key = rng.choice([*job, "extra"])
        job[key] = rng.choice([None, 3, -1.5, True, "", "box", "../../etc", [1, "a"], {"a": 1}, "x" * 70000,
                               {"n_iter": "5"}, {"min_covar": float("nan")}, {"n_states": "auto"},
                               _mutate_text(rng, SHELF)])
    return job


def test_a_hostile_job_is_answered_with_our_error_counted_and_never_raised(tmp_path):
    from learning.service import LearningService

    demos = tmp_path / "demos"
    demos.mkdir()
    (demos / "a.bvh").write_text("")
    from learning.service import LearningConfig

    service = LearningService.__new__(LearningService)  # the job path alone: no session, no store
    service.config, service.demos_root = LearningConfig(jobs_per_minute=10_000), tmp_path.resolve()
    service.jobs_refused, service.faults, service._taken = collections.Counter(), collections.Counter(), \
        collections.deque()
    service._jobs = SimpleNamespace(put_nowait=lambda job: None)
    service._publish_progress = lambda *a, **k: None
    rng, answers = random.Random(1), []
    for _ in range(300):
        payload = json.dumps(_job(rng, str(demos))).encode() if rng.random() < 0.9 else bytes(
            rng.randrange(256) for _ in range(rng.randrange(64)))
        query = SimpleNamespace(payload=zenoh.ZBytes(payload), key_expr="motionmesh/learning/jobs",
                                reply=lambda key, data: answers.append(json.loads(data)))
        service._on_job(query)  # raises nothing, whatever came
    assert len(answers) == 300
    refused = [a for a in answers if not a["ok"]]
    assert len(refused) == sum(service.jobs_refused.values()) > 100
    assert all(isinstance(a["error"], str) and "\n" not in a["error"] for a in refused)
    assert service.jobs_refused["internal"] == 0  # every refusal was a check's, with its reason


def test_a_mutated_meta_is_taken_or_refused_by_the_controller(robot):
    from controller.core import ControllerConfig, ControllerCore

    meta = {"robot": "hrp4", "robot_id": robot.description_id, "joint_names": list(robot.joint_names),
            "period_s": 0.005, "posture": "standing", "kinematic": False, "lockstep": True, "velocity_scale": 1.0,
            "objects": [{"name": "box", "points": np.zeros((8, 3)).tolist()}], "obstacles": []}
    rng = random.Random(2)
    for _ in range(300):
        mutated = dict(meta)
        key = rng.choice(list(meta))
        mutated[key] = rng.choice([None, 0, -1, 1e300, "standing", "sitting", True, [], {}, [[1, 2]], "x", "0" * 64])
        try:
            ControllerCore(ControllerConfig()).configure(mutated)
        except MotionMeshError as exc:
            assert "\n" not in str(exc)


def test_commands_that_are_not_this_robots_are_dropped_by_ups_recorder(robot):
    from motionmesh.app.up import _Recorder
    from motionmesh.wire import CommandMessage, encode_command

    recorder = _Recorder.__new__(_Recorder)
    recorder.commands, recorder._joints = {}, len(robot.joint_names)
    rng = random.Random(3)
    good = encode_command(CommandMessage(7, np.zeros(len(robot.joint_names)), "", False))
    for _ in range(300):
        data = bytearray(good)
        for _ in range(rng.randrange(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        recorder._on_command(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda d=bytes(data): d)))
    recorder._on_command(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: encode_command(
        CommandMessage(9, np.zeros(3), "", False)))))  # another robot's joint count
    recorder._on_command(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: good)))
    assert 9 not in recorder.commands and 7 in recorder.commands
    assert all(len(v) == len(robot.joint_names) and np.isfinite(v).all() for v in recorder.commands.values())


@pytest.mark.parametrize("robot_toml_edit", ["name = 3", "name = \"\"", "urdf = 5", "[soles]\nframes = 1"])
def test_a_mutated_robot_folder_is_one_line(tmp_path, robot_toml_edit):
    import shutil

    from motionmesh.robots import registry
    from motionmesh.robots.registry import use_robot

    folder = tmp_path / "lab"
    shutil.copytree(Path(registry.__file__).parent / "hrp4", folder, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    toml = folder / "robot.toml"
    toml.write_text(robot_toml_edit + "\n" + "\n".join(l for l in toml.read_text().splitlines()
                                                       if not l.startswith(("name =", "urdf =", "[soles]", "frames ="))))
    with pytest.raises(MotionMeshError) as error:
        use_robot(str(folder))
    assert "\n" not in str(error.value)
