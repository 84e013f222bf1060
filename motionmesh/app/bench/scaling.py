"""Models of other sizes for the tick's scaling figures, built from the box model's own rows.

``resized_model(model, n)``: the box's 24 robot points and 8 corners become n points: fewer
by dropping the corners and then robot points; more by adding copies of the corners moved
by a few centimetres (more object points, as a finer object would give). Every edge of the
new mesh takes the learned rows (prototype, variance, weights, HMM) of the box edge between
its points' sources, so the controller faces the same kind of targets, only more of them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from motionmesh.distance_mesh import all_edges
from motionmesh.model_artifact import HMMParams, MeshModel

#: Where the k-th added corner copy sits relative to its corner, m (k = 1, 2, ...).
_COPY_STEP_M = np.array([0.013, -0.011, 0.017])


def resized_model(model: MeshModel, n_points: int) -> MeshModel:
    """The model with ``n_points`` points (module docstring)."""
    kinds = list(model.point_kinds)
    n_robot = kinds.count("robot")
    n_object = len(kinds) - n_robot
    if n_points <= n_robot:
        source = list(range(n_points))
        offsets = np.zeros((0, 3))
        robot_count = n_points
    else:
        extra = n_points - n_robot
        corners = [n_robot + (k % n_object) for k in range(extra)]
        source = list(range(n_robot)) + corners
        offsets = np.array([(k // n_object) * _COPY_STEP_M for k in range(extra)])
        robot_count = n_robot
    edges = all_edges(n_points)
    lookup = {tuple(e): k for k, e in enumerate(model.edges.tolist())}
    rows = []
    for a, b in edges.tolist():
        sa, sb = source[a], source[b]
        if sa == sb:  # a corner and its copy: take the corner's edge to the next corner
            sb = n_robot + ((sa - n_robot + 1) % n_object)
        rows.append(lookup[(min(sa, sb), max(sa, sb))])
    rows = np.array(rows)
    names = [f"{model.point_names[s]}_{k}" if k >= n_robot + n_object else model.point_names[s]
             for k, s in enumerate(source)]
    objects = None
    if len(source) > robot_count:
        trajectory = model.object_trajectory[:, [s - n_robot for s in source[robot_count:]]]
        objects = trajectory + offsets[None]
    hmm = model.hmm
    hmm = dataclasses.replace(hmm, means=hmm.means[:, rows], covars=hmm.covars[:, rows],
                              cross_covars=hmm.cross_covars[:, rows])
    return MeshModel(
        robot=model.robot, scenario=f"{model.scenario}-{n_points}", point_names=names,
        point_kinds=["robot"] * robot_count + ["object"] * (len(source) - robot_count), edges=edges,
        edge_fixed=model.edge_fixed[rows], rate_hz=model.rate_hz, times_s=model.times_s,
        prototype=model.prototype[:, rows], variance=model.variance[:, rows], weights=model.weights[:, rows],
        hmm=HMMParams(**{f.name: getattr(hmm, f.name) for f in dataclasses.fields(hmm)}),
        joint_baseline=model.joint_baseline, object_trajectory=objects, metadata=dict(model.metadata))
