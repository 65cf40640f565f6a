"""BIDS eye-tracking physio recordings: ``*_physio.tsv[.gz]`` with a JSON sidecar.

The sidecar (same name, ``.json``; a UTF-8 BOM is accepted) must declare
``SamplingFrequency`` (Hz), ``StartTime`` (s), ``Columns`` and
``PhysioType: "eyetrack"``. The TSV has no header; ``n/a`` is a missing value.

Clock: sample ``i`` is at ``StartTime + i / SamplingFrequency`` seconds (the
BIDS definition), so ``time_eye`` may start at a negative time when the
recording began before the task's zero. A ``timestamp`` column, when
present, is kept unchanged as ``eye_timestamp``.

Angles: ``x_coordinate``/``y_coordinate`` in pixels are turned into yaw and
pitch (pitch positive down, the screen's y axis points down) with the
sidecar's ``ScreenResolution`` (px), ``ScreenSize`` (m) and
``ScreenDistance`` (m); the ``screen_*`` options override them. With
``SampleCoordinateUnits`` ``deg`` or ``rad`` the columns are angles already.
Without geometry only ``gaze_x``/``gaze_y`` are stored.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common

if TYPE_CHECKING:
    import xarray as xr

REQUIRED_SIDECAR = ("SamplingFrequency", "StartTime", "Columns")


def sidecar_path(path: Path) -> Path:
    """``x_physio.json`` for ``x_physio.tsv`` or ``x_physio.tsv.gz``."""
    name = path.name
    for ext in (".tsv.gz", ".tsv"):
        if name.endswith(ext):
            return path.with_name(name[: -len(ext)] + ".json")
    return path.with_suffix(".json")


def read_sidecar(path: Path) -> dict[str, Any]:
    """The JSON sidecar of a physio file, checked for the keys the reader needs."""
    side = sidecar_path(path)
    if not side.exists():
        raise FormatError(
            f"{path}: the BIDS sidecar {side.name} is missing; it must give "
            f"{', '.join(REQUIRED_SIDECAR)} and PhysioType"
        )
    try:
        meta = json.loads(side.read_bytes().decode("utf-8-sig"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise FormatError(f"{side}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise FormatError(f"{side}: expected a JSON object, found {type(meta).__name__}")
    missing = [k for k in REQUIRED_SIDECAR if k not in meta]
    if missing:
        raise FormatError(f"{side}: missing required key(s) {', '.join(missing)}")
    kind = meta.get("PhysioType", "eyetrack")
    if kind != "eyetrack":
        raise FormatError(f"{side}: PhysioType is {kind!r}, expected 'eyetrack'")
    try:
        rate = float(meta["SamplingFrequency"])
        float(meta["StartTime"])
    except (TypeError, ValueError):
        raise FormatError(
            f"{side}: SamplingFrequency and StartTime must be numbers, found "
            f"{meta['SamplingFrequency']!r} and {meta['StartTime']!r}"
        ) from None
    if not rate > 0:
        raise FormatError(f"{side}: SamplingFrequency must be positive, found {rate}")
    if not isinstance(meta["Columns"], list) or not meta["Columns"]:
        raise FormatError(f"{side}: Columns must be a non-empty list of column names")
    return meta


def _floats(value: Any, n: int) -> list[float] | None:
    if value is None:
        return None
    if isinstance(value, str):
        value = [v for v in value.replace("x", ",").split(",") if v.strip()]
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    return arr.tolist() if arr.size == n else None


def read_physio(
    path: Path,
    *,
    screen_distance_m: float | None = None,
    screen_size_m: Any = None,
    screen_resolution_px: Any = None,
    trial: str | None = None,
) -> xr.Dataset:
    """Read a BIDS eye-tracking physio file into a ``gaze`` dataset (stream ``eye``)."""
    from ..schemas import gaze

    path = Path(path)
    meta = read_sidecar(path)
    columns = [str(c) for c in meta["Columns"]]
    _, cols = common.read_table(path, delimiter="\t", header=False, names=columns)
    rate = float(meta["SamplingFrequency"])
    start = float(meta["StartTime"])
    n = len(next(iter(cols.values())))
    if n == 0:
        raise FormatError(f"{path}: no samples")
    t = start + np.arange(n) / rate
    variables: dict[str, Any] = {}
    for c in columns:
        values = common.numeric(path, c, cols[c], first_line=1)
        if c in ("x_coordinate", "y_coordinate"):
            continue
        name = "eye_timestamp" if c == "timestamp" else c
        variables[name] = (("time_eye",), values, {"source_column": c})
    units = str(meta.get("SampleCoordinateUnits", "pixel")).lower()
    if "x_coordinate" in cols and "y_coordinate" in cols:
        x = common.numeric(path, "x_coordinate", cols["x_coordinate"], first_line=1)
        y = common.numeric(path, "y_coordinate", cols["y_coordinate"], first_line=1)
        if units in ("deg", "rad", "degree", "degrees", "radian", "radians"):
            s = common.angle_scale(units, where=f"{path}: ")
            variables["eye_pitch"] = y * s
            variables["eye_yaw"] = (("time_eye",), x * s, {"units": "rad"})
        else:
            variables["gaze_x"] = (("time_eye",), x, {"units": "pixel"})
            variables["gaze_y"] = (("time_eye",), y, {"units": "pixel"})
            res = _floats(screen_resolution_px or meta.get("ScreenResolution"), 2)
            size = _floats(screen_size_m or meta.get("ScreenSize"), 2)
            dist = screen_distance_m or meta.get("ScreenDistance")
            if res and size and dist:
                yaw, pitch = common.screen_angles(
                    x, y, resolution_px=res, size_m=size, distance_m=float(dist), where=f"{path}: "
                )
                variables["eye_pitch"] = pitch
                variables["eye_yaw"] = (("time_eye",), yaw, {"units": "rad"})
    info = common.clock_info(t, path=path, stream="eye", rate_hz=rate)
    device = " ".join(str(meta[k]) for k in ("Manufacturer", "ManufacturersModelName") if k in meta)
    info.update(source_file=str(path), device=device or "eye tracker (BIDS)", start_time_s=start)
    ds = gaze.from_numpy(
        {"eye": t},
        variables,
        trial=trial or common.trial_name(path, strip=("physio",)),
        source_file=str(path),
        device=device or "eye tracker (BIDS)",
        reader="cgstore.formats.readers.bids_eyetrack",
        bids_sidecar=json.dumps(meta),
    )
    return common.annotate_clocks(ds, {"eye": info})


def read_bids(path: Path, **options: Any) -> dict[str, Any]:
    """Registry entry: ``{"/gaze/<trial>": dataset}``."""
    ds = read_physio(path, **options)
    return {f"/gaze/{ds.attrs['trial']}": ds}


def _sniff(path: Path, head: bytes) -> bool:
    name = path.name
    if not (name.endswith("_physio.tsv") or name.endswith("_physio.tsv.gz")):
        return False
    side = sidecar_path(path)
    if not side.exists():
        return False
    try:
        meta = json.loads(side.read_bytes().decode("utf-8-sig"))
    except ValueError:
        return False
    return isinstance(meta, dict) and meta.get("PhysioType") == "eyetrack"


FORMAT = register(
    FileFormat(
        name="bids_eyetrack",
        description="BIDS eye-tracking physio (*_physio.tsv[.gz] + JSON sidecar)",
        extensions=(".tsv", ".gz"),
        read=read_bids,
        sniff=_sniff,
        priority=6,
        options=("screen_distance_m", "screen_size_m", "screen_resolution_px", "trial"),
    )
)
