"""``motionmesh model view``: a learned model as a rerun recording.

A model keeps distances, not points: the prototype d^_t (eq. 2) of every pair. So each drawn
frame places the points by multidimensional scaling of its own d^_t (classical MDS refined by
SMACOF, :func:`controller.edge_selection.mean_points_from_prototype`), turned onto the model's
object trajectory where it has one (a rigid fit on the object points; elsewhere onto the
previous frame), and draws every edge between them coloured by its weight W_t
(:class:`motionmesh.recording_mesh.MeshColours`). Beside it, for the edges a user picks by name
(or the five heaviest), the weight, the variance S_t and d^_t over the whole motion, as columns:
``/edges/weight/<a>-<b>``, ``/edges/variance/<a>-<b>``, ``/edges/prototype/<a>-<b>``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motionmesh.errors import MotionMeshError
from motionmesh.recording import recording_path
from motionmesh.recording_mesh import MeshColours, edge_segments

TIMELINE = "model_time"
#: Frames drawn per second of motion.
VIEW_RATE_HZ = 20.0
#: Edges plotted when none is named: the heaviest by their mean weight.
DEFAULT_EDGE_COUNT = 5


def edge_index(model, name: str) -> int:
    """The edge ``A:B`` (point names, either order) of a model, or a one-line error."""
    parts = name.split(":")
    index = {point: k for k, point in enumerate(model.point_names)}
    if len(parts) != 2 or not all(p in index for p in parts):
        unknown = [p for p in parts if p not in index]
        raise MotionMeshError(f"--edge {name!r}: give two of the model's points as A:B"
                              + (f" ({', '.join(unknown)} not among {', '.join(model.point_names)})" if unknown else ""))
    a, b = sorted(index[p] for p in parts)
    matches = np.flatnonzero((model.edges[:, 0] == a) & (model.edges[:, 1] == b))
    if not len(matches):
        raise MotionMeshError(f"--edge {name!r}: not an edge of this model")
    return int(matches[0])


def heaviest_edges(model, count: int = DEFAULT_EDGE_COUNT) -> list[int]:
    """The ``count`` free edges with the largest mean weight."""
    free = np.flatnonzero(~np.asarray(model.edge_fixed, dtype=bool))
    return [int(k) for k in free[np.argsort(model.weights[:, free].mean(axis=0))[::-1][:count]]]


def _fit(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with R orthogonal (a reflection allowed: MDS cannot tell a cloud from its mirror
    image) minimising |R source + t - target|."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((target - mu_t).T @ (source - mu_s))
    rotation = u @ vt
    return rotation, mu_t - rotation @ mu_s


def frame_points(model, frames) -> np.ndarray:
    """(len(frames), n, 3) points for the frames: MDS of each d^_t, fitted as the module says."""
    from controller.edge_selection import mean_points_from_prototype

    objects = [k for k, kind in enumerate(model.point_kinds) if kind == "object"]
    previous, out = None, []
    for frame in frames:
        points = mean_points_from_prototype(model.prototype[frame], model.edges, model.n_points, iterations=60)
        if model.object_trajectory is not None and len(objects) >= 3:
            rotation, shift = _fit(points[objects], model.object_trajectory[frame])
        elif previous is not None:
            rotation, shift = _fit(points, previous)
        else:
            rotation, shift = np.eye(3), -points.mean(axis=0)
        points = points @ rotation.T + shift
        out.append(points)
        previous = points
    return np.array(out)


def write_model_recording(model, out, edge_names=(), rate_hz: float = VIEW_RATE_HZ, progress=None) -> dict:
    """Write ``out`` (.rrd); returns what it holds (frames drawn, the plotted edges' names)."""
    import rerun as rr

    from motionmesh.recording_blueprint import model_blueprint

    out = recording_path(out)
    if not 0 < rate_hz <= model.rate_hz:
        raise MotionMeshError(f"--rate must be within (0, {model.rate_hz:g}] Hz, got {rate_hz:g}")
    picked = [edge_index(model, name) for name in edge_names] or heaviest_edges(model)
    step = max(int(round(model.rate_hz / rate_hz)), 1)
    frames = list(range(0, model.n_frames, step))
    colours = MeshColours(model)
    names = [f"{model.point_names[a]}:{model.point_names[b]}" for a, b in model.edges]
    tmp = out.with_name(out.name + ".partial")
    rec = rr.RecordingStream("motionmesh-model")
    rec.save(str(tmp))
    try:
        rec.send_blueprint(model_blueprint())
        rec.log("/mesh", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("/model", rr.TextDocument(
            f"{model.scenario} for {model.robot}: {model.n_points} points, {model.n_edges} edges, {model.n_frames} "
            f"frames at {model.rate_hz:g} Hz, model {model.model_id[:12]}. Points placed by MDS of each frame's d^_t "
            "(a model keeps distances, not points)."), static=True)
        kinds = np.array([kind == "object" for kind in model.point_kinds])
        chunk = 20
        for start in range(0, len(frames), chunk):
            batch = frames[start:start + chunk]
            clouds = frame_points(model, batch)
            for frame, points in zip(batch, clouds):
                rec.set_time(TIMELINE, duration=float(model.times_s[frame]))
                rec.log("/mesh/points", rr.Points3D(points, labels=model.point_names, radii=0.008,
                                                    colors=np.where(kinds[:, None], [[230, 180, 50]], [[200, 200, 200]])))
                rec.log("/mesh/edges", rr.LineStrips3D(edge_segments(points, model.edges).astype(np.float32),
                                                       colors=colours.weight_colours(frame), radii=0.0012))
            if progress is not None:
                progress(len(batch))
        index = [rr.TimeColumn(TIMELINE, duration=np.asarray(model.times_s, dtype=float))]
        for k in picked:
            a, b = model.edges[k]
            entity = f"{model.point_names[a]}-{model.point_names[b]}"
            for series, values in (("weight", model.weights[:, k]), ("variance", model.variance[:, k]),
                                   ("prototype", model.prototype[:, k])):
                rec.send_columns(f"/edges/{series}/{entity}", indexes=index, columns=rr.Scalars.columns(scalars=values))
        rec.flush()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)  # whole, or not at all
        raise
    rec.disconnect()
    tmp.replace(out)
    return {"out": str(out), "frames": len(frames), "edges": [names[k] for k in picked]}
