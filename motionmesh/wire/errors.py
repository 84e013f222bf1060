"""The wire's one error."""

from motionmesh.errors import MotionMeshError


class WireError(MotionMeshError):
    """A message that cannot be parsed (its reason says why), or a key that cannot be built."""
