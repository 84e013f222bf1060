"""Demonstrations -> model: the offline learning job (paper sec. II-A, II-B, III).

    files -> import -> resample to 200 Hz -> check the task -> retarget onto the robot
          -> distance mesh per frame (link-link on the robot, link-object on the human)
          -> left-right HMM + GMR over time (eq. 1-2) -> W_t = f(S_t^-1) (eq. 4)
          -> joint-angle baseline (HMM/GMR on the retargeted joint angles)
          -> one model artifact
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learning.demonstration import LEARNING_RATE_HZ, Demonstration
from learning.demos.loader import find_demonstration_files, load_demonstration
from learning.hmm_gmr import SpatioTemporalHMM
from learning.retarget import Retargeter, RetargetResult
from learning.settings import LearnSettings
from learning.weighting import movement_relative_variance, precision_to_weight
from motionmesh import __version__
from motionmesh.config import Scenario, load_scenario
from motionmesh.distance_mesh import all_edges, edge_lengths
from motionmesh.errors import DemonstrationError
from motionmesh.kinematics import RobotKinematics, rigid_edges
from motionmesh.model_artifact import SCHEMA_VERSION, HMMParams, JointBaseline, MeshModel, save_model
from motionmesh.robots.registry import load_robot

Progress = Callable[[str, int], Callable[[int], None]]


def check_task(demo: Demonstration, scenario: Scenario) -> None:
    """Reject a demonstration of another task than ``scenario`` with a clear message."""
    missing_kp = [p for p in scenario.robot_points if p not in demo.keypoint_names]
    if missing_kp:
        raise DemonstrationError(f"{demo.source}: lacks keypoints {missing_kp} needed by scenario {scenario.name!r}")
    have = set(demo.object_point_names)
    if scenario.object_points:
        missing = [p for p in scenario.object_points if p not in have]
        if missing:
            raise DemonstrationError(
                f"{demo.source}: has no object points {', '.join(missing)}: not a {scenario.name!r} demonstration "
                f"(its object-marker file should sit beside it with the same name)")
    elif have:
        raise DemonstrationError(
            f"{demo.source}: carries object points ({', '.join(sorted(have)[:3])}, ...): "
            f"not a {scenario.name!r} demonstration, which has no objects")
    if demo.scenario is not None and demo.scenario != scenario.name:
        raise DemonstrationError(f"{demo.source}: is a {demo.scenario!r} demonstration, not {scenario.name!r}")


@dataclass(frozen=True)
class MeshData:
    """Distance-mesh sequences of several demonstrations of one scenario."""

    scenario: Scenario
    edges: np.ndarray
    sequences: list[np.ndarray]  # (T_i, E) per demonstration, metres


def mesh_points(result: RetargetResult, scenario: Scenario, object_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """The scenario's n mesh points over one retargeted demonstration: (on the robot, on the
    human), each (T, n, 3) m, the object points the same in both."""
    index = {n: i for i, n in enumerate(result.point_names)}
    rob_idx = [index[p] for p in scenario.robot_points]
    obj_idx = [list(object_names).index(p) for p in scenario.object_points]
    objects = result.object_points[:, obj_idx]
    on_robot = np.concatenate([result.robot_points[:, rob_idx], objects], axis=1)
    on_human = np.concatenate([result.human_points[:, rob_idx], objects], axis=1)
    return on_robot, on_human


def mesh_sequence(result: RetargetResult, scenario: Scenario, object_names: Sequence[str]) -> np.ndarray:
    """(T, E) distance mesh of one retargeted demonstration (paper sec. II-A and III).

    Link-link distances come from the robot (retargeted), link-object distances from the
    human directly, so the human-robot modelling error the paper discusses is kept.
    """
    on_robot, on_human = mesh_points(result, scenario, object_names)
    edges = all_edges(scenario.n_points)
    n_rob = len(scenario.robot_points)
    both_robot = (edges[:, 0] < n_rob) & (edges[:, 1] < n_rob)
    return np.where(both_robot, edge_lengths(on_robot, edges), edge_lengths(on_human, edges))


def fixed_edges(robot_kin: RobotKinematics, scenario: Scenario) -> np.ndarray:
    """Edges left out of the cost: fixed by the robot's geometry, or inside one rigid object."""
    edges = all_edges(scenario.n_points)
    n_rob = len(scenario.robot_points)
    mask = rigid_edges(robot_kin, edges, n_rob)
    # The object points of a scenario belong to one rigid object (the box): constant distances.
    mask |= (edges[:, 0] >= n_rob) & (edges[:, 1] >= n_rob)
    return mask


def _no_progress(label: str, total: int) -> Callable[[int], None]:
    return lambda n: None


def mesh_sequences(paths: Sequence[str | Path], scenario, robot, settings: LearnSettings,
                   progress: Progress = _no_progress, import_options: dict | None = None):
    """The demonstrations' distance-mesh sequences (sec. II-A), the learning step's input.

    Returns:
        (files, demonstrations resampled to the learning rate, retargeting results, one
        (frames, E) distance sequence per demonstration).
    """
    files = find_demonstration_files(list(paths))
    if not files:
        raise DemonstrationError(f"no demonstration files in {', '.join(map(str, paths))}")
    demos = []
    for path in files:
        demo = load_demonstration(path, **(import_options or {}))
        check_task(demo, scenario)
        demos.append(demo.resampled(LEARNING_RATE_HZ))
    if len(demos) == 1:
        warnings.warn("one demonstration: the variance reflects only the spread within each HMM state, "
                      "not between repetitions; record several for meaningful weights", stacklevel=3)
    retargeter = Retargeter(robot, settings.retarget)
    tick = progress("retargeting", sum(d.frames for d in demos))
    results = [retargeter.retarget(d, tick) for d in demos]
    sequences = [mesh_sequence(r, scenario, d.object_point_names) for r, d in zip(results, demos)]
    return files, demos, results, sequences


def learn(
    paths: Sequence[str | Path],
    scenario_name: str | Scenario,
    robot_name: str,
    settings: LearnSettings,
    progress: Progress = _no_progress,
    import_options: dict | None = None,
) -> MeshModel:
    """Learn a distance-mesh model (and the joint-angle baseline) from demonstration files.
    ``scenario_name``: a task's name, a scenario file's path, or a :class:`Scenario` (a job's,
    from the text it carried)."""
    started = time.time()
    scenario = scenario_name if isinstance(scenario_name, Scenario) else load_scenario(scenario_name)
    robot = load_robot(robot_name)
    files, demos, results, sequences = mesh_sequences(paths, scenario, robot, settings, progress, import_options)

    mesh_kin = RobotKinematics(robot, scenario.robot_points)
    edge_fixed = fixed_edges(mesh_kin, scenario)
    durations = [d.duration_s for d in demos]
    n_states = settings.resolved_states(durations, min(d.frames for d in demos))
    selection = None
    if settings.n_states == "auto" and len(sequences) < 3:
        warnings.warn(f"{len(sequences)} demonstration(s): too few to leave one out and choose the number of "
                      f"states; {n_states} from the duration (about one per 0.4 s)", stacklevel=2)
    elif settings.n_states == "auto":
        from learning.state_count import candidate_counts, choose_n_states

        candidates = candidate_counts(n_states, min(len(s) for s in sequences))
        tick = progress("choosing the number of states", len(candidates))
        n_states, selection = choose_n_states(sequences, LEARNING_RATE_HZ, candidates, settings.min_covar,
                                              progress=lambda done, total: tick(1))

    tick = progress("learning", 2)
    hmm = SpatioTemporalHMM(n_states=n_states, n_iter=settings.n_iter, min_covar=settings.min_covar,
                            time_base=settings.time_base)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the single-demo case is reported above
        hmm.fit(sequences, LEARNING_RATE_HZ)
    times = hmm.reproduction_times(LEARNING_RATE_HZ)
    prototype, variance = hmm.predict(times)
    basis = variance if settings.weight_basis == "precision" else \
        movement_relative_variance(variance, prototype, settings.min_covar)
    weights = precision_to_weight(basis, exponent=settings.weight_exponent,
                                  dynamic_range=settings.weight_dynamic_range, mask=edge_fixed)
    tick(1)

    baseline = SpatioTemporalHMM(n_states=n_states, n_iter=settings.n_iter, min_covar=1e-6,
                                 time_base=settings.time_base)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        baseline.fit([r.joint_angles for r in results], LEARNING_RATE_HZ)
    joint_prototype, joint_variance = baseline.predict(times)
    joint_prototype = np.clip(joint_prototype, robot.lower, robot.upper)
    object_trajectory = None
    if scenario.object_points:
        object_trajectory = _object_prototype(results, demos, scenario, n_states, settings, times)
    # The robot's points where the retargeting put them, for the spring selection's directions
    # (a multidimensional scaling of the prototype misplaces them by 5.7 cm rms on the box).
    mean_points = np.concatenate([mesh_points(r, scenario, d.object_point_names)[0]
                                  for r, d in zip(results, demos)]).mean(axis=0)
    tick(1)

    metadata = {
        "software": f"motionmesh {__version__}",
        "created_unix": started,
        "learn_seconds": time.time() - started,
        "demonstrations": [
            {"path": str(f), "frames": d.original_frames, "rate_hz": d.original_rate_hz,
             "format": d.source_format, "retarget_error_rms_m": r.target_error_rms_m}
            for f, d, r in zip(files, demos, results)
        ],
        "settings": {
            "n_states": n_states, "n_iter": settings.n_iter, "min_covar": settings.min_covar,
            "time_base": settings.time_base, "weight_exponent": settings.weight_exponent,
            "weight_dynamic_range": settings.weight_dynamic_range, "weight_basis": settings.weight_basis,
        },
        "robot_mass_kg": robot.mass,
        # the robot's robot.toml and URDF: a controller of a robot described otherwise refuses the model
        "robot_id": robot.description_id,
        # the task's scenario file: a model learned from a file given by path carries it by content
        "scenario_toml": scenario.source,
    }
    if selection is not None:
        metadata["state_selection"] = selection
    return MeshModel(
        robot=robot.name,
        scenario=scenario.name,
        point_names=list(scenario.point_names),
        point_kinds=["robot"] * len(scenario.robot_points) + ["object"] * len(scenario.object_points),
        edges=all_edges(scenario.n_points),
        edge_fixed=edge_fixed,
        rate_hz=LEARNING_RATE_HZ,
        times_s=times,
        prototype=prototype,
        variance=variance,
        weights=weights,
        hmm=HMMParams.from_estimator(hmm),
        joint_baseline=JointBaseline(
            joint_names=list(robot.joint_names),
            prototype=joint_prototype,
            variance=joint_variance,
            hmm=HMMParams.from_estimator(baseline),
        ),
        object_trajectory=object_trajectory,
        mean_points=mean_points,
        metadata=metadata,
    )


def _object_prototype(results, demos, scenario, n_states, settings, times) -> np.ndarray:
    """(T, O, 3) GMR mean of the object points' coordinates over the demonstrations."""
    coords = []
    for result, demo in zip(results, demos):
        idx = [list(demo.object_point_names).index(p) for p in scenario.object_points]
        coords.append(result.object_points[:, idx].reshape(demo.frames, -1))
    hmm = SpatioTemporalHMM(n_states=n_states, n_iter=settings.n_iter, min_covar=1e-6, time_base=settings.time_base)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        hmm.fit(coords, LEARNING_RATE_HZ)
    mean, _ = hmm.predict(times)
    return mean.reshape(len(times), len(scenario.object_points), 3)


def learn_to_file(out: Path, *args, **kwargs) -> MeshModel:
    """:func:`learn`, then write the artifact atomically (nothing is written on failure)."""
    model = learn(*args, **kwargs)
    save_model(model, out)
    return model


__all__ = ["learn", "learn_to_file", "check_task", "mesh_points", "mesh_sequence", "fixed_edges", "SCHEMA_VERSION"]
