"""The learning service's model store and the service over real Zenoh sessions on loopback."""

import os
import time

import pytest

from learning.model_store import ModelStore
from learning.service import LearningConfig, LearningService
from motionmesh.model_artifact import MeshModel
from motionmesh.wire import decode_json, encode_json, keys
from motionmesh.wire.session import open_session
from tests.test_services import _free_endpoint, _run


def test_the_store_keeps_every_version_and_answers_the_newest(box_model, tmp_path):
    store = ModelStore(tmp_path / "store")
    assert store.latest("hrp4", "box") is None
    first = store.add(box_model)
    assert first["version"] == 1 and store.add(box_model) == first  # the same model once
    assert store.latest("hrp4", "box").model_id == box_model.model_id
    assert [e["version"] for e in store.index("hrp4", "box")] == [1]


def test_a_model_written_without_its_index_entry_is_found_and_a_damaged_one_skipped(box_model, tmp_path):
    store = ModelStore(tmp_path)
    store.add(box_model)
    folder = tmp_path / "hrp4" / "box"
    # a kill -9 after the model file, before the index: the file is complete, the index old
    data = bytearray(box_model.to_bytes())
    (folder / "2-0123456789ab.mmm").write_bytes(bytes(data))
    assert [e["version"] for e in store.index("hrp4", "box")] == [1, 2]
    data[100] ^= 0xFF  # and a newest version damaged on disk: the one before it is answered
    (folder / "3-0123456789ab.mmm").write_bytes(bytes(data))
    assert store.latest("hrp4", "box").model_id == box_model.model_id
    # a torn index (not JSON) is rebuilt from the files
    (folder / "index.json").write_text("[{")
    assert [e["version"] for e in store.index("hrp4", "box")] == [1, 2, 3]


@pytest.fixture()
def service(tmp_path):
    endpoint = _free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    service = LearningService(LearningConfig(store=str(tmp_path / "store"), demos_root=str(tmp_path)), connect=endpoint)
    thread, errors = _run(service.run, "learning")
    client = open_session(connect=endpoint)
    deadline = time.monotonic() + 20
    while not _ask(client, keys.learning_jobs(), b"{}", timeout_s=1.0) and time.monotonic() < deadline:
        pass  # until the service's queryables have reached the client (slow on a loaded machine)
    yield service, client
    service.stop()
    thread.join(10)
    assert not errors
    client.close()
    hub.close()


def _ask(client, key, payload=None, timeout_s=5.0):
    replies = list(client.get(key, payload=payload, timeout=timeout_s))
    return [r.ok for r in replies if r.ok is not None]


def test_latest_answers_the_stores_newest_model_to_a_late_joiner(service, box_model):
    learning, client = service
    assert _ask(client, keys.model_latest("hrp4", "box")) == []
    learning.store.add(box_model)
    (sample,) = _ask(client, keys.model_latest("hrp4", "box"))
    assert MeshModel.from_bytes(sample.payload.to_bytes()).model_id == box_model.model_id
    header = decode_json(sample.attachment.to_bytes())
    assert header["model_id"] == box_model.model_id and header["version"] == 1


@pytest.mark.parametrize("job, reason", [
    (b"not json", "not JSON"),
    ({"scenario": "box"}, "needs 'demos'"),
    ({"demos": "{tmp}/missing", "scenario": "box"}, "no such file or folder"),
    ({"demos": "/nonexistent", "scenario": "box"}, "must lie under the service's demos root"),
    ({"demos": "/etc/passwd", "scenario": "box"}, "must lie under the service's demos root"),  # exists: not said
    ({"demos": "../../etc", "scenario": "box"}, "must lie under the service's demos root"),
    ({"demos": "{tmp}", "scenario": "dance"}, "unknown scenario"),
    ({"demos": "{tmp}", "scenario": "box", "settings": {"n_states": 1_000_000}}, "at most 200 states"),
])
def test_a_bad_job_is_refused_with_its_reason(service, job, reason, tmp_path):
    _, client = service
    (tmp_path / "a.bvh").write_text("")  # a demonstration file under the service's demos root
    payload = job if isinstance(job, bytes) else encode_json({k: v.replace("{tmp}", str(tmp_path)) if isinstance(v, str)
                                                              else v for k, v in job.items()})
    (sample,) = _ask(client, keys.learning_jobs(), payload)
    reply = decode_json(sample.payload.to_bytes())
    assert reply["ok"] is False and reason in reply["error"]


def test_a_job_trains_reports_progress_stores_and_publishes_the_model(service, tmp_path):
    from learning.demos.generate import generate_demonstrations

    learning, client = service
    demos = tmp_path / "demos"
    generate_demonstrations("clap", demos, count=2, seed=3)
    progress, published = [], []
    client.declare_subscriber(keys.learning_progress(), lambda s: progress.append(decode_json(s.payload.to_bytes())))
    client.declare_subscriber(keys.model("hrp4", "clap"), lambda s: published.append(s.payload.to_bytes()))
    deadline = time.monotonic() + 30
    while not learning._progress.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)  # the service knows of the listener before the job, whose first word is "queued"
    (sample,) = _ask(client, keys.learning_jobs(), encode_json({"demos": str(demos), "scenario": "clap",
                                                               "robot": "hrp4", "settings": {"n_states": 4}}))
    reply = decode_json(sample.payload.to_bytes())
    assert reply["ok"], reply
    deadline = time.monotonic() + 120
    while not any(p.get("state") in ("done", "failed") for p in progress) and time.monotonic() < deadline:
        time.sleep(0.2)
    states = [p["state"] for p in progress if p["job"] == reply["job"]]
    assert states[0] == "queued" and "running" in states and states[-1] == "done", progress[-1]
    while not published and time.monotonic() < deadline:  # the model (MB) may come after "done" (bytes)
        time.sleep(0.05)
    assert published and MeshModel.from_bytes(published[0]).scenario == "clap"
    model = learning.store.latest("hrp4", "clap")
    assert model is not None and model.model_id == progress[-1]["model_id"]
    assert model.hmm.n_states == 4 and os.listdir(tmp_path / "store" / "hrp4" / "clap")


def test_learning_service_add_serves_a_model_learned_offline(box_model, tmp_path, capsys):
    """``learning-service --add MODEL.mmm``: the file joins the store before the service answers
    (compose learns offline); a bad file is one line, exit 2, and the store is left untouched."""
    import subprocess
    import sys

    from motionmesh.app.cli import main
    from motionmesh.model_artifact import save_model

    bad = tmp_path / "bad.mmm"
    bad.write_bytes(b"not a model")
    store = tmp_path / "store"
    assert main(["learning-service", "--store", str(store), "--add", str(bad), "--connect", _free_endpoint()]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.mmm" in err and "Traceback" not in err
    assert not store.exists()

    path = save_model(box_model, tmp_path / "box.mmm")
    endpoint = _free_endpoint()
    hub = open_session(connect="", listen=endpoint)
    service = subprocess.Popen([sys.executable, "-m", "motionmesh", "learning-service", "--store", str(store),
                                "--add", str(path), "--connect", endpoint], stdout=subprocess.PIPE, text=True)
    try:
        answered, deadline = [], time.monotonic() + 60
        while not answered and time.monotonic() < deadline:
            answered = _ask(hub, keys.model_latest("hrp4", "box"), timeout_s=1.0)
        assert answered, "the learning service never answered"
        assert MeshModel.from_bytes(answered[0].payload.to_bytes()).model_id == box_model.model_id
    finally:
        service.terminate()
        out, _ = service.communicate(timeout=20)
        hub.close()
    assert f"{path} is hrp4/box version 1" in out


@pytest.mark.parametrize("key", ["motionmesh/models/../../latest", "motionmesh/models/hrp4/../latest",
                                 "motionmesh/models/*/*/latest", "motionmesh/models/hrp4/**/latest"])
def test_a_latest_query_on_a_key_that_is_no_robots_and_tasks_is_counted_and_answers_nothing(service, box_model, key):
    learning, client = service
    learning.store.add(box_model)
    assert _ask(client, key, timeout_s=1.0) == []
    assert learning.faults["foreign_keys"] >= 1
    (sample,) = _ask(client, keys.model_latest("hrp4", "box"))  # the store's own still answers
    assert MeshModel.from_bytes(sample.payload.to_bytes()).model_id == box_model.model_id


def test_the_store_refuses_names_that_leave_it(tmp_path):
    from motionmesh.errors import ConfigError

    store = ModelStore(tmp_path / "store")
    for robot, task in (("..", ".."), ("hrp4", "../x"), ("hrp4", "*")):
        with pytest.raises(ConfigError):
            store.latest(robot, task)


def test_jobs_beyond_the_queue_or_the_rate_are_refused_at_once(tmp_path):
    import collections
    from types import SimpleNamespace

    import zenoh

    from learning.service import JOBS_QUEUED

    (tmp_path / "a.bvh").write_text("")
    service = LearningService(LearningConfig(store=str(tmp_path / "store"), demos_root=str(tmp_path),
                                             jobs_per_minute=JOBS_QUEUED + 2))
    service._publish_progress = lambda *a, **k: None
    answers = []
    job = encode_json({"demos": str(tmp_path), "scenario": "box"})
    def send(count):
        for _ in range(count):
            service._on_job(SimpleNamespace(payload=zenoh.ZBytes(job), key_expr=keys.learning_jobs(),
                                            reply=lambda key, data: answers.append(decode_json(data))))

    send(JOBS_QUEUED + 1)  # the last finds the queue full
    while not service._jobs.empty():
        service._jobs.get_nowait()  # the worker took them
    send(3)  # two more this minute, then the rate
    assert [a["ok"] for a in answers] == [True] * JOBS_QUEUED + [False, True, True, False], answers
    assert service.jobs_refused == collections.Counter({"busy": 1, "rate": 1})
    assert "busy" in answers[JOBS_QUEUED]["error"] and "this minute" in answers[-1]["error"]
