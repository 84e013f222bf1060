"""The controller's one settings object: every option of the method, the ``[controller]`` table.

:class:`ControllerConfig` is what ``motionmesh controller``, ``up`` and ``reproduce`` take, under
the same names as flags and through ``--config`` (its ``[controller]`` table, with
``[controller.ik]`` for the gains and limits of :class:`~controller.settings.IKSettings`).
:func:`controller.build.build_controller` makes the tick's controller from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from controller.rejoin import REJOINS
from controller.settings import IKSettings
from motionmesh.errors import ConfigError
from motionmesh.config import POSTURES, check_task_name

METHODS = ("mesh", "joint")
SELECTIONS = ("simple", "spring")
MANIPULABILITY_SCALINGS = ("none", "median", "scale-only")
#: Why constraints off runs only on a kinematic robot (said by every command that refuses it).
CONSTRAINTS_OFF_NEEDS_KINEMATIC = ("constraints off holds the robot's base in place (Fig. 6, left), which only a kinematic "
                                   "robot can do (`motionmesh reproduce --physics off`): a simulated or real robot "
                                   "stands on its own feet")


@dataclass(frozen=True)
class ControllerConfig:
    """The ``[controller]`` section of a service config (module docstring).

    Attributes:
        name: this controller's key chunk (``motionmesh/controller/<name>/...``).
        robot: the robot name whose state it answers (``motionmesh/robot/<robot>/...``).
        task: the model's task (``motionmesh/models/<robot>/<task>``).
        settle_s: time to move from the measured posture onto the model's first frame, s
            (the paper starts on the first frame; a robot starts where it stands).
        start_at_s: the robot time (the states' ``time_s``) at which the motion starts, what
            ``up`` runs; None: wait for ``start`` on the control queryable. A controller that
            first sees the robot after that time (restarted after a crash) joins the motion from
            the measured posture, at the phase ``rejoin`` picks.
        speed: how fast the motion plays, its settle included (1: as demonstrated); None: at the
            bridge's ``velocity_scale`` (its meta; a robot's first runs are slow, the
            simulation's are not), so that its safety filter seldom has to cut a step.
        method: ``mesh``, the paper's distance mesh (eq. 10-17), or ``joint``, its joint-angle
            baseline (eq. 29, the model's ``joint_baseline``).
        posture: ``standing`` (free-flyer base, balance and feet in the primary task) or
            ``sitting`` (the waist welded on a seat, the legs locked: Fig. 4, bottom).
        constraints: the primary task's balance and feet (eq. 15-16); off holds the base in place
            (Fig. 6, left), which only a kinematic robot can do. Self-collision (eq. 17) stays on.
        manipulability: W_t = D_man S_t^-1 (eq. 21) instead of f(S_t^-1), reweighted every tick
            at the measured configuration (mesh only).
        manipulability_scaling: how D_man enters (with ``manipulability``): ``none`` (as eq. 21
            writes it, m/s per rad/s; it also scales the whole cost, by ~0.1-0.2 on HRP-4, and that
            is part of the paper's effect), ``median`` (over its median on the active edges, so the
            typical edge keeps its weight), or ``scale-only`` (a control, not the method: every
            weight times the median D_man, so no edge is weighted by its own manipulability).
        edges_fraction: the share of the mesh's edges kept (sec. II-E), in (0, 1]; 1 keeps all.
        selection: with ``edges_fraction`` below 1, how they are chosen: ``simple`` (the largest
            weights) or ``spring`` (eq. 23-28; the default: the paper's better one, Fig. 7).
        rejoin: where a late join picks the motion up: ``matched`` (the default: the frame, up to
            the clock's, whose learned mesh the measured scene matches best, :mod:`controller.rejoin`;
            a robot held through a restart is where it stopped, not where the clock has got to)
            or ``clock`` (the robot's current time: what a controller joining on time does anyway).
        ik: the gains, limits and the one tick budget (``[controller.ik]``, :class:`IKSettings`).
        trusted_keys: the public keys (64 hex digits, or ``.pub`` files: ``motionmesh keys init``)
            whose signatures the controller takes models from the wire by (:mod:`motionmesh.signing`);
            none: it takes no model from the wire, only the file it is given (``--model``), which
            the operator chose. ``up`` makes a key pair for its run and trusts it.
    """

    name: str = "main"
    robot: str = "hrp4"
    task: str = "box"
    settle_s: float = 1.0
    start_at_s: float | None = None
    speed: float | None = None
    method: str = "mesh"
    posture: str = "standing"
    constraints: bool = True
    manipulability: bool = False
    manipulability_scaling: str = "none"
    edges_fraction: float = 1.0
    selection: str = "spring"
    rejoin: str = "matched"
    ik: IKSettings = field(default_factory=IKSettings)
    trusted_keys: tuple[str, ...] = ()

    def __post_init__(self):
        check_task_name(self.task, "the controller's task")
        if not self.settle_s >= 0:
            raise ConfigError(f"the controller's settle_s must be >= 0, got {self.settle_s}")
        if self.speed is not None and not 0 < self.speed <= 1:
            raise ConfigError(f"the controller's speed must be in (0, 1], got {self.speed}")
        if self.start_at_s is not None and not self.start_at_s >= 0:
            raise ConfigError(f"the controller's start_at_s must be >= 0, got {self.start_at_s}")
        for name, allowed in (("method", METHODS), ("posture", POSTURES), ("selection", SELECTIONS),
                              ("manipulability_scaling", MANIPULABILITY_SCALINGS), ("rejoin", REJOINS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"the controller's {name} must be one of {', '.join(allowed)}, "
                                  f"got {getattr(self, name)!r}")
        if not 0 < self.edges_fraction <= 1:
            raise ConfigError(f"the controller's edges_fraction must be in (0, 1], got {self.edges_fraction}")
        if self.manipulability and self.method != "mesh":
            raise ConfigError("manipulability weighting (eq. 21) weights the distance mesh: it needs method mesh, "
                              "not joint")
        if not isinstance(self.ik, IKSettings):
            raise ConfigError(f"the controller's ik must be IKSettings, got {type(self.ik).__name__}")
        if not self.ik.tick_budget_s < self.ik.dt:
            raise ConfigError(f"the controller's tick budget ({self.ik.tick_budget_s:g} s) must be shorter than its "
                              f"period ({self.ik.dt:g} s): a tick answers its state before the next one")

    def options(self) -> dict:
        """The method's options as they act (telemetry, ``summary.json``, ``metrics.json``): an
        option that has no effect under the others is None (the scaling without manipulability,
        the selection with every edge kept)."""
        return {"method": self.method, "posture": self.posture, "constraints": self.constraints,
                "manipulability": self.manipulability,
                "manipulability_scaling": self.manipulability_scaling if self.manipulability else None,
                "edges_fraction": self.edges_fraction,
                "selection": self.selection if self.edges_fraction < 1.0 else None}
