"""The app layer: the one package that composes the services (the CLI, ``up`` and the service
commands, ``reproduce``, ``experiments``, ``bench``).

The services (``learning``, ``controller``, ``robot_bridge``) import only the kernel (the rest
of ``motionmesh``), never each other nor this package; ``tests/test_layout.py`` checks it.
"""
