"""The default layouts sent in motionmesh's recordings (rerun blueprints): what a user sees
when a recording opens, before touching anything."""

from __future__ import annotations

#: Limb of a joint by the words in its name (HRP-4's and JVRC-1's names), first match wins.
_LIMB_WORDS = (("leg", ("HIP", "KNEE", "ANKLE")), ("arm", ("SHOULDER", "ELBOW", "WRIST", "HAND")))


def limb_of(joint_name: str) -> str:
    """"left arm", "right leg", ... or "torso and head" for a joint name."""
    upper = joint_name.upper()
    for limb, words in _LIMB_WORDS:
        if any(word in upper for word in words):
            side = "left" if upper.startswith("L_") else "right" if upper.startswith("R_") else ""
            return f"{side} {limb}".strip()
    return "torso and head"


def joints_by_limb(joint_names) -> dict[str, list[str]]:
    """The joints grouped by :func:`limb_of`, in a fixed order of limbs."""
    order = ("right arm", "left arm", "torso and head", "right leg", "left leg")
    groups: dict[str, list[str]] = {}
    for name in joint_names:
        groups.setdefault(limb_of(name), []).append(name)
    return {limb: groups[limb] for limb in sorted(groups, key=lambda g: order.index(g) if g in order else len(order))}


#: Where the 3D views look from and at, m (world frame: the robot at the origin facing +x, the
#: table in front of it): front right, above the table, the whole robot and both places in view.
EYE_POSITION = (1.6, -1.3, 1.45)
EYE_TARGET = (0.2, 0.0, 0.75)


def joint_series_path(limb: str) -> str:
    """The entity of a limb's joint series: ``/joints/right_arm``, ``/joints/torso_and_head``."""
    return "/joints/" + limb.replace(" ", "_")


def run_blueprint(joint_names):
    """A run: the 3D scene (robot, objects, balance) twice on the left, with the mesh coloured
    by weight above and by relative error below; on the right
    the controller's c_cf, tick time and iterations and the COM margin above, each limb's
    commanded vs measured angles in tabs below, and the events."""
    import rerun.blueprint as rrb

    def scene(name, layer, hidden):
        return rrb.Spatial3DView(
            name=name, origin="/",
            contents=["+ /**", "- /joints/**", "- /controller/**", "- /balance/**", "- /events",
                      "- /*/collision_geometries/**", f"- /world/mesh/{hidden}"],
            eye_controls=rrb.EyeControls3D(position=EYE_POSITION, look_target=EYE_TARGET, eye_up=(0.0, 0.0, 1.0)))

    scenes = rrb.Vertical(scene("distance mesh: weight W_t (dark low, yellow high)", "weight", "error"),
                          scene("distance mesh: relative error vs d^_t (green 0, red 20 %)", "error", "weight"))
    controller = rrb.Vertical(
        rrb.TimeSeriesView(name="c_cf (eq. 6)", origin="/controller/c_cf"),
        rrb.TimeSeriesView(name="tick time, ms", origin="/controller/tick_ms"),
        rrb.TimeSeriesView(name="solver iterations", origin="/controller/iterations"),
        rrb.TimeSeriesView(name="COM margin in the support polygon, m", origin="/balance/com_margin"),
        rrb.TimeSeriesView(name="ticks held, commands rejected (so far)", origin="/",
                           contents=["/controller/holds", "/bridge/commands_rejected"]),
    )
    limbs = rrb.Tabs(*[rrb.TimeSeriesView(name=f"{limb}: commanded vs measured, rad", origin=joint_series_path(limb))
                       for limb in joints_by_limb(joint_names)])
    events = rrb.TextLogView(name="events", origin="/events")
    return rrb.Blueprint(
        rrb.Horizontal(scenes, rrb.Vertical(controller, limbs, events, row_shares=[3, 3, 1]), column_shares=[3, 2]),
        collapse_panels=True,
    )


def model_blueprint():
    """A model: the prototype mesh in 3D beside the picked edges' weight, variance and d^_t."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="prototype distance mesh d^_t, edges by weight W_t", origin="/mesh",
                              eye_controls=rrb.EyeControls3D(position=EYE_POSITION, look_target=EYE_TARGET,
                                                             eye_up=(0.0, 0.0, 1.0))),
            rrb.Vertical(rrb.TimeSeriesView(name="weight W_t (eq. 4)", origin="/edges/weight"),
                         rrb.TimeSeriesView(name="variance S_t (eq. 2), m^2", origin="/edges/variance"),
                         rrb.TimeSeriesView(name="prototype d^_t, m", origin="/edges/prototype")),
            column_shares=[3, 2]),
        collapse_panels=True,
    )


def demos_blueprint(joint_names):
    """Demonstrations: the human's keypoints and bones beside the retargeted robot and the
    object, above the robot's joint angles by limb, the COM margin and the events."""
    import rerun.blueprint as rrb

    scene = rrb.Spatial3DView(
        name="retargeted robot, and the human at its left", origin="/",
        contents=["+ /**", "- /joints/**", "- /balance/**", "- /events", "- /*/collision_geometries/**"],
        eye_controls=rrb.EyeControls3D(position=(2.4, -0.6, 1.6), look_target=(0.2, 0.5, 0.8), eye_up=(0.0, 0.0, 1.0)))
    limbs = rrb.Tabs(*[rrb.TimeSeriesView(name=f"{limb}, rad", origin=joint_series_path(limb))
                       for limb in joints_by_limb(joint_names)])
    side = rrb.Vertical(limbs, rrb.TimeSeriesView(name="robot's COM margin in its support polygon, m",
                                                  origin="/balance/com_margin"),
                        rrb.TextLogView(name="demonstrations", origin="/events"), row_shares=[3, 1, 1])
    return rrb.Blueprint(rrb.Horizontal(scene, side, column_shares=[3, 2]), collapse_panels=True)
