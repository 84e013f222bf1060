"""TRC marker-file reader (OpenSim / Motion Analysis), used for object points.

Layout (tab separated)::

    PathFileType  4  (X/Y/Z)  box_000.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames  [UpAxis]
    120  120  240  8  m  120  1  240  [Z]
    Frame#  Time  box_c0  <tab>  <tab>  box_c1 ...
            X1  Y1  Z1  X2  Y2  Z2 ...
    1  0.000  x  y  z  ...

An empty cell (or a row cut short) is a lost marker (NaN); a skipped ``Frame#`` is a missing
frame. Both become gaps, interpolated when short and rejected when long
(``learning.demonstration.fill_gaps``, at the file's own rate).

Units come from ``Units`` (mm, cm, m, in). The up axis: an optional ``UpAxis`` column in the
header (our generator writes ``Z``: its TRC files are Z-up metres); without it the marker
file is taken to share its body file's axes, so the body file's up-axis rotation applies.
Either way the body's ground shift applies, so objects and body stay in one frame.

Object points belong to the body file with the same stem (``box_000.bvh`` + ``box_000.trc``)
and are resampled onto its time base (sample k at k / body rate; both files start at their
first sample).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from learning.demonstration import fill_gaps
from learning.demos.skeleton_map import (
    FrameConversion,
    parse_up_axis,
    read_text_file,
    resample_uniform,
    up_rotation,
)
from motionmesh.errors import DemonstrationError

TRC_UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "inch": 0.0254, "inches": 0.0254}


@dataclass(frozen=True)
class TrcData:
    """A TRC file as read.

    Attributes:
        marker_names: the M marker names.
        positions: (T, M, 3) in the file's units and axes; NaN where a marker was lost.
        rate_hz: ``DataRate``.
        units: ``Units`` (lower case).
        scale_m: metres per file unit.
        up_axis: the header's ``UpAxis`` (e.g. ``"z"``), or None when it has none.
        header: every header key -> value as text.
        first_frame: the first ``Frame#``.
        source: file name.
    """

    marker_names: tuple[str, ...]
    positions: np.ndarray
    rate_hz: float
    units: str
    scale_m: float
    up_axis: str | None
    header: dict
    first_frame: int
    source: str

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])


def _cells(line: str) -> list[str]:
    return line.rstrip("\r\n").split("\t") if "\t" in line else line.split()


def read_trc(path: str | Path) -> TrcData:
    """Parse a TRC file; missing markers and frames are NaN (not yet filled)."""
    source = str(path)
    text = read_text_file(path, "TRC marker")
    lines = text.splitlines()
    if not lines[0].strip().lower().startswith("pathfiletype"):
        raise DemonstrationError(f"{source}: not a TRC file: expected 'PathFileType' first, found {lines[0][:40]!r}")
    if len(lines) < 5:
        raise DemonstrationError(f"{source}: truncated TRC: the header needs 5 lines, found {len(lines)}")
    keys = [c.strip() for c in _cells(lines[1]) if c.strip()]
    values = [c.strip() for c in _cells(lines[2])]
    header = {k: (values[i] if i < len(values) else "") for i, k in enumerate(keys)}
    lower = {k.lower(): v for k, v in header.items()}

    def number(key: str, kind=float):
        try:
            return kind(float(lower[key.lower()]))
        except (KeyError, ValueError):
            raise DemonstrationError(f"{source}: TRC header lacks a valid {key} (got {lower.get(key.lower())!r})") from None

    rate = number("DataRate")
    if not rate > 0:
        raise DemonstrationError(f"{source}: DataRate must be positive, got {rate}")
    n_frames = number("NumFrames", int)
    n_markers = number("NumMarkers", int)
    units = lower.get("units", "").lower()
    if units not in TRC_UNITS_M:
        raise DemonstrationError(f"{source}: unknown TRC Units {header.get('Units', '')!r}; use mm, cm, m or in")
    up_text = next((lower[k] for k in ("upaxis", "up_axis", "verticalaxis") if lower.get(k)), None)
    up_axis = None
    if up_text:
        parse_up_axis(up_text, source)
        up_axis = up_text.strip().lower()

    name_cells = _cells(lines[3])
    if len(name_cells) < 2 or name_cells[0].strip().lower() not in ("frame#", "frame"):
        raise DemonstrationError(f"{source}: TRC line 4 must start with 'Frame#  Time', found {lines[3][:40]!r}")
    names = tuple(c.strip() for c in name_cells[2:] if c.strip())
    if len(names) != n_markers:
        raise DemonstrationError(f"{source}: header says NumMarkers {n_markers} but line 4 names {len(names)} markers")
    if len(set(names)) != len(names):
        raise DemonstrationError(f"{source}: marker names repeat")

    width = 2 + 3 * n_markers
    rows: list[tuple[int, list[float]]] = []
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = _cells(line)
        if len(cells) > width and any(c.strip() for c in cells[width:]):
            raise DemonstrationError(f"{source}: line {lineno}: {len(cells)} columns, expected {width} "
                                     f"(Frame#, Time, 3 per marker)")
        cells = (cells + [""] * width)[:width]
        try:
            frame_no = int(float(cells[0]))
            vals = [float(c) if c.strip() else np.nan for c in cells[2:]]
        except ValueError:
            raise DemonstrationError(f"{source}: line {lineno}: not numbers: {line.strip()[:40]!r}") from None
        rows.append((frame_no, vals))
    if not rows:
        raise DemonstrationError(f"{source}: TRC has no data rows")
    numbers = [r[0] for r in rows]
    if any(b <= a for a, b in zip(numbers, numbers[1:])):
        raise DemonstrationError(f"{source}: Frame# values are not increasing")
    span = numbers[-1] - numbers[0] + 1
    if n_frames not in (len(rows), span):
        raise DemonstrationError(f"{source}: frame count mismatch: header says NumFrames {n_frames} but the file has "
                                 f"{len(rows)} rows (truncated?)")
    positions = np.full((span, n_markers, 3), np.nan)
    for frame_no, vals in rows:
        positions[frame_no - numbers[0]] = np.asarray(vals).reshape(n_markers, 3)
    return TrcData(names, positions, float(rate), units, TRC_UNITS_M[units], up_axis, header, numbers[0], source)


def objects_on_body_time(
    trc: TrcData,
    body_conversion: FrameConversion,
    body_rate_hz: float,
    body_frames: int,
) -> np.ndarray:
    """The markers (T_body, M, 3) in the body's demonstration frame at the body's sample times.

    Gaps are filled (or rejected) at the TRC's own rate first. The body clip must not run
    past the marker file by more than half a marker frame; a single marker frame is held.
    """
    filled = fill_gaps(trc.positions, trc.rate_hz, trc.marker_names, trc.source)
    if trc.up_axis is not None:
        axis, sign = parse_up_axis(trc.up_axis, trc.source)
        rotation = up_rotation(axis, sign)
    else:
        rotation = body_conversion.rotation
    # The body's ground shift with the markers' own scale and axes.
    metres = replace(body_conversion, scale_m=trc.scale_m, rotation=rotation).apply(filled)
    t_trc = np.arange(trc.frames) / trc.rate_hz
    t_body = np.arange(body_frames) / body_rate_hz
    if t_body[-1] > t_trc[-1] + 0.5 / trc.rate_hz:
        raise DemonstrationError(f"{trc.source}: covers {t_trc[-1]:.3f} s but its body file runs {t_body[-1]:.3f} s")
    return resample_uniform(t_trc, metres, t_body)
