"""From a stored trial to a fitted one: head pitch, cycles, fit, results beside the streams."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError, SchemaError

from . import fit, gait, headpose, signals
from .model import DEG

if TYPE_CHECKING:
    import xarray as xr


def head_pitch(
    ds: Any,
    source: str = "auto",
    *,
    head_markers: str | Sequence[str] | None = None,
    subject: str | None = None,
) -> tuple[str, np.ndarray, str, dict[str, Any]]:
    """Head pitch of a trial: ``(clock dim, values rad, source used, description)``.

    ``source``: ``"stored"`` (``head_pitch``), ``"markers"`` (any head-marker
    set: presets, ``head_markers`` pairs or a rigid-body fit, see
    :mod:`.headpose`), ``"bvh"`` (``Head`` joint), ``"imu"`` (``imu_pitch``)
    or ``"auto"`` (the first of these that the trial has; ``head_markers``
    makes it ``markers``). The description says how (method, markers,
    subject, up axis).
    """
    sources = ("stored", "markers", "bvh", "imu")
    if source not in ("auto", *sources):
        raise ParameterError(
            f"head-pitch source {source!r}: expected auto, stored, markers, bvh or imu"
        )
    if source == "auto":
        order = ["markers"] if head_markers else list(sources)
    else:
        order = [source]
    reasons = []
    for s in order:
        if s == "stored" and "head_pitch" in ds:
            return "time_mocap", np.asarray(ds["head_pitch"].values, float), s, {}
        has = {"markers": "marker_position", "bvh": "joint_rotation"}.get(s)
        if has and has in ds:
            try:
                clock, pitch, desc = headpose.head_pitch(
                    ds, head_markers=head_markers, subject=subject
                )
                return clock, pitch, s, desc
            except SchemaError as exc:
                reasons.append(str(exc))
        if s == "imu" and "imu_pitch" in ds:
            return "time_imu", signals.head_pitch_from_imu(ds), s, {"method": "imu pitch"}
    raise SchemaError(
        f"trial {ds.attrs.get('trial', '?')!r}: no head pitch from {', '.join(order)}"
        + (f" ({'; '.join(reasons)})" if reasons else "")
    )


def obstacle_geometry(
    ds: Any,
    cycles: Any,
    obstacle: Sequence[float],
    up: int | None = None,
    *,
    head_markers: str | Sequence[str] | None = None,
    subject: str | None = None,
) -> dict[str, np.ndarray]:
    """``theta_G`` and horizontal distance to ``obstacle`` (m, lab frame) at each mid-cycle.

    The head centre is the mean of the head markers the head pitch uses (any
    known set, or ``head_markers``) or the BVH ``Head`` joint.
    """
    from . import bodypoints

    pts = bodypoints.points(ds, subject)
    _, _, how = headpose.head_pitch(ds, head_markers=head_markers, subject=subject)
    if up is None:
        up = "XYZ".index(how["up_axis"])
    names = [n for part in how["markers"].split(",") for n in part.split("/") if n]
    centre = np.nanmean(np.stack([pts.track(m) for m in names]), axis=0)
    t = pts.times(ds)
    ob = np.asarray(obstacle, dtype=float)
    g, dist = [], []
    for t0, t1 in zip(cycles.start, cycles.end, strict=True):
        i = int(np.argmin(np.abs(t - (t0 + t1) / 2)))
        d = ob - centre[i]
        horiz = np.hypot(*np.delete(d, up))
        dist.append(horiz)
        g.append(np.arctan2(-d[up], horiz))
    return {"theta_g": np.asarray(g), "distance": np.asarray(dist)}


def fit_dataset(
    ds: Any,
    *,
    kind: str = "step",
    cycle_source: str = "auto",
    head_source: str = "auto",
    foot: str = "right",
    obstacle: Sequence[float] | None = None,
    theta_vmax_deg: float = 20.0,
    fix_mu: bool = False,
    head_markers: str | Sequence[str] | None = None,
    foot_markers: Sequence[str] | None = None,
    subject: str | None = None,
) -> tuple[Any, fit.FitResult]:
    """Fit a trial; returns the trial with the fit stored beside its streams, and the fit.

    Examples
    --------
    >>> from pathlib import Path
    >>> from cgstore.formats.readers.c3d import read_c3d_trial
    >>> p = Path(__file__).resolve().parents[3] / "shared/data/mocap/PiG_Motion-FlatFoot-Full.c3d"
    >>> fitted, result = fit_dataset(read_c3d_trial(p))
    >>> bool(result.rmse_head_deg.max() < 1.0)
    True
    """
    dim, head, used_head, how = head_pitch(
        ds, head_source, head_markers=head_markers, subject=subject
    )
    cycles, used_cycles = gait.trial_cycles(
        ds, kind=kind, source=cycle_source, foot=foot, foot_markers=foot_markers, subject=subject
    )
    strikes = strike_check(ds, used_cycles, foot_markers=foot_markers, subject=subject)
    t_eye = ds["time_eye"].values if "eye_pitch" in ds else None
    eye = ds["eye_pitch"].values.astype(float) if "eye_pitch" in ds else None
    geometry = (
        obstacle_geometry(ds, cycles, obstacle, head_markers=head_markers, subject=subject)
        if obstacle is not None
        else None
    )
    result = fit.fit_trial(
        ds[dim].values,
        head,
        cycles,
        t_eye=t_eye,
        eye=eye,
        fix_mu=fix_mu,
        geometry=geometry,
        theta_vmax_rad=theta_vmax_deg * DEG,
    )
    out = fit.to_dataset(
        ds,
        result,
        head=None if used_head == "stored" else head,
        head_dim=dim,
        fit_head_source=used_head,
        fit_cycle_source=used_cycles,
        fit_method="scipy.optimize.least_squares (trf, bounds), per cycle",
        fit_head_method=json.dumps(how),
        fit_eye_note=eye_note(ds, result),
        fit_strike_check=json.dumps(strikes),
    )
    if "marker_position" in ds and ds.sizes.get("marker", 0):
        out = add_foot_heights(out, foot_markers=foot_markers, subject=subject)
    return out, result


def strike_check(
    ds: Any, used: str, *, foot_markers: Sequence[str] | None, subject: str | None
) -> dict[str, Any]:
    """On a trial whose cycles come from its events: detected vs recorded heel strikes.

    Empty when the cycles were not from events or detection is impossible
    (the reason is then under ``"detection"``).
    """
    if used != "events":
        return {}
    try:
        detected = gait.detect_heel_strikes(ds, foot_markers=foot_markers, subject=subject)
    except (SchemaError, ParameterError, NumericalError) as exc:
        return {"detection": f"not possible: {exc}"}
    return gait.compare_strikes(gait.strikes_from_events(ds), detected)


def eye_note(ds: Any, result: fit.FitResult) -> str:
    """Why the eye part of the fit is missing (``""`` when every cycle fitted the eye)."""
    if "eye_pitch" not in ds:
        return "no eye stream in the trial (eye_pitch); only the head was fitted"
    left_out = sorted({f.message for f in result.fits if f.message.startswith("eye left out")})
    n = sum(1 for f in result.fits if not np.isfinite(f.rmse_eye_deg))
    if not n:
        return ""
    return f"{n} of {len(result.fits)} cycles without eye fit: " + (
        "; ".join(left_out) or "eye fit failed"
    )


def add_foot_heights(
    ds: Any, *, foot_markers: Sequence[str] | None = None, subject: str | None = None
) -> xr.Dataset:
    """Add ``foot_height_left``/``foot_height_right`` (time_mocap, m): the lower of heel and toe.

    Heel and toe markers of any marker set (:func:`.bodypoints.foot_landmarks`);
    heights are above each marker's floor level (its 2nd percentile); trials
    without heel markers are returned unchanged.
    """
    from . import bodypoints

    pts = bodypoints.points(ds, subject)
    try:
        heels, toes, _ = bodypoints.foot_landmarks(pts, foot_markers)
    except (SchemaError, ParameterError):
        return ds
    up = bodypoints.vertical_axis(pts)
    new = {}
    for side in ("left", "right"):
        parts = []
        for label in (heels.get(side), toes.get(side)):
            if label is not None:
                parts.append(signals.above_floor(pts.track(label)[:, up]))
        if parts:
            with np.errstate(all="ignore"):
                low = np.nanmin(np.stack(parts), axis=0) if len(parts) > 1 else parts[0]
            new[f"foot_height_{side}"] = (
                ("time_mocap",),
                low,
                {"units": "m", "long_name": f"{side} foot height above the floor"},
            )
    return ds.assign(new) if new else ds


def resample_onto(
    ds: Any,
    variable: str,
    onto: str,
    *,
    method: str = "linear",
    max_gap_s: float | str | None = "auto",
) -> xr.Dataset:
    """Add ``<variable>_on_<stream>``: ``variable`` on the clock ``onto`` (e.g. ``time_mocap``).

    Only done when asked; the new variable records ``resample_method``,
    ``resampled_from`` (the source clock) and its rate. The original stays as recorded.

    Examples
    --------
    >>> import numpy as np
    >>> from cgstore.formats.schemas import gaze
    >>> ds = gaze.from_numpy({"eye": np.arange(4) / 2, "mocap": np.arange(7) / 4},
    ...                      {"eye_pitch": np.arange(4.0)})
    >>> out = resample_onto(ds, "eye_pitch", "time_mocap")
    >>> out.eye_pitch_on_mocap.values.round(2).tolist()
    [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    """
    if variable not in ds:
        raise ParameterError(f"trial {ds.attrs.get('trial', '?')!r}: no variable {variable!r}")
    dims = ds[variable].dims
    if len(dims) != 1 or not str(dims[0]).startswith("time_"):
        raise ParameterError(f"{variable!r} must be a 1-D stream variable, has dims {dims}")
    if onto not in ds.dims:
        raise ParameterError(
            f"trial has no clock {onto!r}; clocks: {[d for d in ds.dims if d.startswith('time_')]}"
        )
    source = str(dims[0])
    values, attrs = signals.resample(
        ds[variable].values, ds[source].values, ds[onto].values, method=method, max_gap_s=max_gap_s
    )
    attrs.update(resampled_from=source, units=ds[variable].attrs.get("units", ""))
    return ds.assign({f"{variable}_on_{onto[5:]}": ((onto,), values, attrs)})
