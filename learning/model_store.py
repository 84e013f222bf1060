"""The learning service's model store on disk: every version kept, an index, atomic writes.

Layout under the store's folder::

    <robot>/<task>/<n>-<model id[:12]>.mmm     each version, n = 1, 2, ...
    <robot>/<task>/index.json                  [{"version", "file", "model_id", "created"}, ...]

A model file is written atomically first, then the index (also atomically): a kill -9 between
the two leaves a file the index does not list yet, which the next start adds back (ordered by
version), so the store never lists a model that is not complete on disk, and never loses one
that is.
"""

from __future__ import annotations

import datetime
import json
import re
from pathlib import Path

from motionmesh.atomic_file import write_atomic
from motionmesh.errors import ConfigError, ModelFileError
from motionmesh.model_artifact import MeshModel, load_model

_VERSION_FILE = re.compile(r"^(\d+)-([0-9a-f]{12})\.mmm$")


class ModelStore:
    """Versions of models by (robot, task) in ``root`` (created if missing)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def _folder(self, robot: str, task: str) -> Path:
        """The folder of (robot, task), inside the store whatever the names (``..``, a ``/``, a
        wildcard are no robot's or task's: a :class:`~motionmesh.errors.ConfigError`)."""
        from motionmesh.config import check_task_name

        check_task_name(robot, "a robot's name")
        check_task_name(task, "a task's name")
        folder = (self.root / robot / task).resolve()
        if not folder.is_relative_to(self.root.resolve()):  # a link out of the store
            raise ConfigError(f"{robot}/{task} lies outside the model store {self.root}")
        return folder

    def index(self, robot: str, task: str) -> list[dict]:
        """The versions of (robot, task), oldest first; model files the index missed (a kill
        between the two writes) are added back."""
        folder = self._folder(robot, task)
        path = folder / "index.json"
        entries = []
        if path.is_file():
            try:
                entries = json.loads(path.read_text())
            except (ValueError, RecursionError):
                entries = []  # rebuilt from the files below
        if not isinstance(entries, list):
            entries = []
        # only entries naming a version file of this folder: an index edited to name another file
        # serves nothing
        entries = [e for e in entries if isinstance(e, dict) and isinstance(e.get("file"), str)
                   and _VERSION_FILE.match(e["file"]) and isinstance(e.get("version"), int)]
        listed = {e["file"] for e in entries}
        for file in sorted(folder.glob("*.mmm")) if folder.is_dir() else []:
            match = _VERSION_FILE.match(file.name)
            if match and file.name not in listed:
                entries.append({"version": int(match.group(1)), "file": file.name, "model_id": None, "created": None})
        return sorted((e for e in entries if (folder / e["file"]).is_file()), key=lambda e: e["version"])

    def add(self, model: MeshModel, signature: dict | None = None) -> dict:
        """Store ``model`` as the next version of its (robot, task); returns its index entry (the
        same model twice is stored once). ``signature``: its detached signature
        (:mod:`motionmesh.signing`), kept in the entry."""
        robot, task = model.robot, model.scenario
        entries = self.index(robot, task)
        for entry in entries:
            if entry.get("model_id") == model.model_id:
                return entry
        folder = self._folder(robot, task)
        folder.mkdir(parents=True, exist_ok=True)
        version = entries[-1]["version"] + 1 if entries else 1
        name = f"{version}-{model.model_id[:12]}.mmm"
        write_atomic(folder / name, model.to_bytes())
        entry = {"version": version, "file": name, "model_id": model.model_id,
                 "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
        if signature is not None:
            entry["signature"] = signature
        write_atomic(folder / "index.json", json.dumps(entries + [entry], indent=1) + "\n")
        return entry

    def latest(self, robot: str, task: str) -> MeshModel | None:
        """The newest complete model of (robot, task), or None. A damaged newest file is skipped
        for the one before it."""
        folder = self._folder(robot, task)
        for entry in reversed(self.index(robot, task)):
            try:
                return load_model(folder / entry["file"])
            except ModelFileError:
                continue
        return None
