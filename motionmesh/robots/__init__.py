"""Robot models: HRP-4 (authored from published facts) and JVRC-1 (jvrc_description).

The API is in :mod:`motionmesh.robots.registry` (``load_robot``, ``build_pinocchio_model``,
``half_sitting_configuration``, ``load_in_pybullet``); each robot's data is in
``<name>/robot.toml``.
"""

#: The robots motionmesh knows: each a folder here (``motionmesh robot check`` checks a new one;
#: add its name here to learn and run on it). Kept free of imports: the CLI reads it.
KNOWN_ROBOTS = ("hrp4", "jvrc1")
