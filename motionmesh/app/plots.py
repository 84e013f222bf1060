"""Figures of reproductions (they read controller metrics, so they live with the tools)."""

from __future__ import annotations

import numpy as np

from motionmesh.model_artifact import MeshModel
from motionmesh.robots.registry import load_robot


def plot_reproduction(model: MeshModel, rec, out, title: str = ""):
    """One PNG of a reproduction: c_cf (eq. 6), cumulative joint error, fastest joint, COM margin."""
    from motionmesh.plots import _figure_module, _save

    plt = _figure_module()
    from controller.metrics import joint_error_curve, joint_speed_curve, signed_distance_to_polygon

    robot = load_robot(model.robot)
    t = rec.times_s
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), constrained_layout=True)
    axes[0, 0].plot(t, rec.c_cf)
    axes[0, 0].set(xlabel="time (s)", ylabel="c_cf", title="imitation cost c_cf (eq. 6)")
    if model.joint_baseline is not None:
        order = [model.joint_baseline.joint_names.index(n) for n in robot.joint_names]
        curve = joint_error_curve(model.joint_baseline.prototype[:, order], rec.joint_angles)
        axes[0, 1].plot(t, curve)
    axes[0, 1].set(xlabel="time (s)", ylabel="rad", title="cumulative joint error sum |theta^ - theta|")
    speed = joint_speed_curve(rec.joint_angles, 1.0 / model.rate_hz)
    axes[1, 0].plot(t[1:], speed)
    axes[1, 0].set(xlabel="time (s)", ylabel="rad/s", title="speed of the fastest joint")
    if rec.support is not None:
        margin = [signed_distance_to_polygon(c, rec.support) for c in rec.com_xy]
        axes[1, 1].plot(t, np.array(margin) * 100)
        axes[1, 1].axhline(0, color="k", lw=0.8)
    axes[1, 1].set(xlabel="time (s)", ylabel="cm", title="COM margin inside the support polygon")
    fig.suptitle(title or f"{model.scenario} on {model.robot}")
    return _save(fig, out, plt)
