"""Generic eye-tracker CSV/TSV with a column map.

Any table with a time column and one or more angle columns becomes a stream
of a ``gaze`` trial. The column map says which file column holds what::

    cgstore convert eye.csv out.h5 --from gaze_csv \\
        --option columns=time=t_ms,eye_elevation=elev --option time_unit=ms

Recognised keys of ``columns`` (file column names as values):

``time`` (required)
    time stamps in ``time_unit`` (``s``, ``ms``, ``us``, ``ns``); the clock
    starts at 0 at the first sample, the original first value is kept in the
    clock's ``time_origin`` attribute.
``eye_pitch``
    eye-in-head pitch, positive looking down, in ``angle_unit``.
``eye_elevation``
    eye-in-head elevation, positive looking up (stored as ``-elevation``).
``eye_yaw``
    horizontal eye angle, in ``angle_unit``.
any other key
    stored as an extra variable of that name on the stream's clock, unconverted.

At least one of ``eye_pitch``/``eye_elevation`` must be mapped for the
``eye`` stream. Empty fields become NaN; rows are never dropped or resampled.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common

if TYPE_CHECKING:
    import xarray as xr

DEFAULT_COLUMNS = {"time": "time", "eye_pitch": "eye_pitch"}
ANGLE_KEYS = ("eye_pitch", "eye_elevation", "eye_yaw")


def read_gaze_table(
    path: Path,
    *,
    columns: Any = None,
    time_unit: str = "s",
    angle_unit: str = "deg",
    stream: str = "eye",
    delimiter: str | None = None,
    rate_hz: float | None = None,
    device: str = "eye tracker (generic CSV)",
    trial: str | None = None,
) -> xr.Dataset:
    """Read a generic gaze table into a ``gaze`` dataset.

    Parameters
    ----------
    path
        CSV/TSV file (gzip allowed, UTF-8 BOM ignored).
    columns
        ``{key: column}`` (or ``"key=column,..."``); default
        ``{"time": "time", "eye_pitch": "eye_pitch"}``.
    time_unit, angle_unit
        Units of the time and angle columns.
    stream
        Stream name: the clock is ``time_<stream>``.
    delimiter
        Field separator (guessed when ``None``).
    rate_hz
        Nominal rate, when the file's rate is known (else 1 / median interval).
    device, trial
        Provenance attributes.

    Returns
    -------
    xarray.Dataset

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "eye.csv"
    >>> _ = p.write_text("t,pitch\\n0,10\\n1000,20\\n")
    >>> ds = read_gaze_table(p, columns="time=t,eye_pitch=pitch", time_unit="ms")
    >>> float(ds.time_eye[1]), round(float(ds.eye_pitch[1]), 4)
    (1.0, 0.3491)
    """
    from ..schemas import gaze

    path = Path(path)
    rate_hz = float(rate_hz) if rate_hz is not None else None
    mapping = common.parse_mapping(columns, option="columns") or dict(DEFAULT_COLUMNS)
    if "time" not in mapping:
        raise FormatError(f"{path}: the column map needs a 'time' entry, got {mapping}")
    if stream == "eye" and not any(k in mapping for k in ("eye_pitch", "eye_elevation")):
        raise FormatError(
            f"{path}: the column map needs 'eye_pitch' or 'eye_elevation' for the eye stream, "
            f"got {mapping}"
        )
    if not stream.replace("_", "").isalnum() or stream != stream.lower():
        raise FormatError(f"stream name {stream!r} must be lower-case letters, digits and _")
    names, cols = common.read_table(path, delimiter=delimiter)
    common.require_columns(path, names, mapping.values())
    ts = common.time_scale(time_unit, where=f"{path}: ")
    rs = common.angle_scale(angle_unit, where=f"{path}: ")
    raw_t = common.numeric(path, mapping["time"], cols[mapping["time"]])
    if raw_t.size == 0:
        raise FormatError(f"{path}: no data rows")
    origin = raw_t[0]
    t = (raw_t - origin) * ts
    dim = f"time_{stream}"
    variables: dict[str, Any] = {}
    for key, col in mapping.items():
        if key == "time":
            continue
        values = common.numeric(path, col, cols[col])
        if key == "eye_elevation":
            key, values = "eye_pitch", -values
        if key in ANGLE_KEYS:
            values = values * rs
        if key == "eye_pitch" and stream == "eye":
            variables[key] = values
        else:
            attrs = {"units": "rad"} if key in ANGLE_KEYS else {"source_column": col}
            variables[key if key != "eye_pitch" else f"eye_pitch_{stream}"] = (
                (dim,),
                values,
                attrs,
            )
    info = common.clock_info(t, path=path, stream=stream, rate_hz=rate_hz)
    info.update(source_file=str(path), device=device, **common.origin_attrs(origin, time_unit))
    ds = gaze.from_numpy(
        {stream: t},
        variables,
        trial=trial or common.trial_name(path),
        source_file=str(path),
        device=device,
        reader="cgstore.formats.readers.gaze_csv",
        column_map=mapping,
    )
    return common.annotate_clocks(ds, {stream: info})


def read_gaze_csv(path: Path, **options: Any) -> dict[str, Any]:
    """Registry entry: ``{"/gaze/<trial>": dataset}``."""
    ds = read_gaze_table(path, **options)
    return {f"/gaze/{ds.attrs['trial']}": ds}


FORMAT = register(
    FileFormat(
        name="gaze_csv",
        description="generic eye-tracker CSV/TSV with a column map (--option columns=...)",
        extensions=(".csv", ".tsv", ".txt"),
        read=read_gaze_csv,
        priority=0,
        options=(
            "columns",
            "time_unit",
            "angle_unit",
            "stream",
            "delimiter",
            "rate_hz",
            "device",
            "trial",
        ),
    )
)
