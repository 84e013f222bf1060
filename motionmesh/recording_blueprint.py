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


def run_blueprint(joint_names):
    """A run: the 3D scene (robot, objects, mesh layers, balance) on the left; on the right
    the controller's c_cf, tick time and iterations and the COM margin above, each limb's
    commanded vs measured angles in tabs below, and the events."""
    import rerun.blueprint as rrb

    scene = rrb.Spatial3DView(name="robot and scene", origin="/",
                              contents=["+ /**", "- /joints/**", "- /controller/**", "- /balance/**", "- /events"])
    controller = rrb.Vertical(
        rrb.TimeSeriesView(name="c_cf (eq. 6)", origin="/controller/c_cf"),
        rrb.TimeSeriesView(name="tick time, ms", origin="/controller/tick_ms"),
        rrb.TimeSeriesView(name="solver iterations", origin="/controller/iterations"),
        rrb.TimeSeriesView(name="COM margin in the support polygon, m", origin="/balance/com_margin"),
    )
    limbs = rrb.Tabs(*[rrb.TimeSeriesView(name=f"{limb}: commanded vs measured, rad", origin="/joints",
                                          contents=[f"/joints/{name}/**" for name in names])
                       for limb, names in joints_by_limb(joint_names).items()])
    events = rrb.TextLogView(name="events", origin="/events")
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Vertical(controller, limbs, events, row_shares=[3, 3, 1]), column_shares=[3, 2]),
        collapse_panels=True,
    )


def model_blueprint():
    """A model: the prototype mesh in 3D beside the picked edges' variance and weight series."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="prototype distance mesh d^_t", origin="/mesh"),
            rrb.Vertical(rrb.TimeSeriesView(name="weight W_t (eq. 4)", origin="/edges", contents=["/edges/**/weight"]),
                         rrb.TimeSeriesView(name="variance S_t (eq. 2), m^2", origin="/edges",
                                            contents=["/edges/**/variance"]),
                         rrb.TimeSeriesView(name="prototype d^_t, m", origin="/edges", contents=["/edges/**/prototype"])),
            column_shares=[3, 2]),
        collapse_panels=True,
    )
