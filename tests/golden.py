"""The committed schema-v1 golden model and what ``summary()`` / ``model info`` must say of it.

tests/test_model_artifact.py builds the model from hand-chosen numbers: 3 points (hand_l,
hand_r robot, box_c0 object), 3 edges of which edge 0 is fixed, 3 frames at 4 Hz (0, 0.25,
0.5 s), 2 HMM states, a joint baseline.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

GOLDEN_V1 = Path(__file__).parent / "data" / "golden" / "model_v1.mmm"


def golden_v1_summary() -> dict:
    """Worked out by hand. The ranges are over edges 1 and 2 only: their variances are 0.125,
    0.0625, 0.0625, 0.03125, 0.125, 0.25 and their weights 0.5, 1, 1, 2, 0.5, 0.25 (edge 0's
    variances 0.5, 0.00390625 and weights 0 are outside both ranges, so counting it would show);
    the id is the file's trailing sha256 of everything before it."""
    data = GOLDEN_V1.read_bytes()
    return {
        "schema_version": 1,
        "model_id": hashlib.sha256(data[:-32]).hexdigest(),
        "robot": "hrp4",
        "scenario": "box",
        "n_points": 3,
        "n_object_points": 1,
        "n_edges": 3,
        "n_edges_fixed": 1,
        "n_frames": 3,
        "rate_hz": 4.0,
        "duration_s": 0.5,
        "n_states": 2,
        "n_demonstrations": 2,
        "variance_min": 0.03125,
        "variance_max": 0.25,
        "weight_min": 0.25,
        "weight_max": 2.0,
        "has_joint_baseline": True,
    }
