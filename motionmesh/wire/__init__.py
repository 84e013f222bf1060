"""The wire between the services (Zenoh): key expressions, message codecs, session config.

Every service imports this package and nothing of another service; what one service tells
another goes through these keys and codecs only. The byte layouts are in ``docs/wire.md`` so
that a program in another language can speak them.
"""

from motionmesh.wire.codecs import (
    COMMAND_MAGIC,
    STATE_MAGIC,
    WIRE_VERSION,
    CommandMessage,
    StateMessage,
    decode_command,
    decode_json,
    decode_state,
    encode_command,
    encode_json,
    encode_state,
)
from motionmesh.wire.errors import WireError
from motionmesh.wire import keys

__all__ = [
    "COMMAND_MAGIC",
    "STATE_MAGIC",
    "WIRE_VERSION",
    "CommandMessage",
    "StateMessage",
    "WireError",
    "decode_command",
    "decode_json",
    "decode_state",
    "encode_command",
    "encode_json",
    "encode_state",
    "keys",
]
