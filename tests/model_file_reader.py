"""An independent reader of motionmesh model files, for the tests.

Written from the file layout in the docstring of ``motionmesh/model_artifact.py`` only; it
must not import anything from motionmesh (a test checks its imports), so that a change to the
real encoder's byte order, dtypes, offsets or checksum cannot be hidden by the same change
in the decoder. Only struct, json, hashlib and numpy.frombuffer with explicit dtypes.

Layout (all integers little-endian):

    0       8   magic b"MMESHMDL"
    8       2   u16 schema version
    10      8   u64 header length H
    18      H   UTF-8 JSON header; "arrays": [[name, dtype, shape], ...] in payload order
    18+H    P   the arrays' raw C-order bytes, back to back
    18+H+P  32  sha256 of bytes [0, 18+H+P)
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAGIC = b"MMESHMDL"
DIGEST_SIZE = 32

# The three dtype strings the layout allows, spelled out (never np.dtype(<header string>)).
DTYPES = {
    "<f8": np.dtype("<f8"),  # little-endian IEEE-754 double
    "<i8": np.dtype("<i8"),  # little-endian two's-complement int64
    "|b1": np.dtype("|b1"),  # one byte, 0 or 1
}


class BadFile(ValueError):
    """The bytes do not follow the documented layout."""


@dataclass
class ModelFile:
    version: int
    header_length: int
    header_bytes: bytes
    header: dict
    payload_offset: int
    payload_length: int
    arrays: dict[str, np.ndarray]
    digest: bytes


def read_model_file(source: bytes | str | Path) -> ModelFile:
    """Parse and verify a model file (its path or bytes); :class:`BadFile` if it is not one."""
    data = source if isinstance(source, bytes) else Path(source).read_bytes()
    if len(data) < 18 + DIGEST_SIZE:
        raise BadFile(f"only {len(data)} bytes")
    magic = data[0:8]
    (version,) = struct.unpack("<H", data[8:10])
    (header_length,) = struct.unpack("<Q", data[10:18])
    if magic != MAGIC:
        raise BadFile(f"magic {magic!r}")
    header_bytes = data[18 : 18 + header_length]
    if len(header_bytes) != header_length:
        raise BadFile("header runs past the end of the file")
    header = json.loads(header_bytes.decode("utf-8"))
    offset = 18 + header_length
    arrays: dict[str, np.ndarray] = {}
    for name, dtype, shape in header["arrays"]:
        dt = DTYPES[dtype]
        count = math.prod(shape)
        size = dt.itemsize * count
        if offset + size > len(data) - DIGEST_SIZE:
            raise BadFile(f"array {name} runs past the payload")
        arrays[name] = np.frombuffer(data, dtype=dt, count=count, offset=offset).reshape(shape).copy()
        offset += size
    if offset + DIGEST_SIZE != len(data):
        raise BadFile(f"payload ends at {offset}, file has {len(data)} bytes")
    digest = data[offset:]
    if hashlib.sha256(data[:offset]).digest() != digest:
        raise BadFile("sha256 does not match")
    return ModelFile(
        version=version,
        header_length=header_length,
        header_bytes=header_bytes,
        header=header,
        payload_offset=18 + header_length,
        payload_length=offset - (18 + header_length),
        arrays=arrays,
        digest=digest,
    )
