"""Head pitch from any head-marker set: preset front/back pairs, a rigid-body (Kabsch) fit, BVH.

Pitch is radians, positive looking *down*, on the clock of the points it
comes from (``time_mocap`` for markers, ``time_bvh`` for a skeleton).

- **Pairs** (Plug-in Gait ``LFHD/LBHD``, ``RFHD/RBHD``; Qualisys
  ``L_HDF/L_HDB`` ...): the pitch of each back-to-front vector, averaged
  over the pairs seen. Absolute, including the markers' anatomical offset.
- **Rigid body** (any three or more head markers): per frame the rotation
  ``R(t)`` that best maps the markers' reference configuration onto the
  frame's (Kabsch 1976, least squares, visible markers only, at least
  three), applied to the head's forward axis. The reference is the first
  frame where every marker is seen; the forward axis there is the
  horizontal direction of travel of the markers' centroid, so the pitch is
  relative to the head's pitch in that frame (the model's baseline takes up
  the constant).
- **BVH**: the ``Head`` joint's forward axis from forward kinematics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError, SchemaError

from . import bodypoints
from .signals import mean_pair_pitch, pitch_of_vectors


def kabsch(reference: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotation ``R`` (3x3) minimising ``sum |R (ref_i - ref_c) - (cur_i - cur_c)|^2``.

    Parameters
    ----------
    reference, current
        ``(n, 3)`` corresponding points, ``n >= 3`` not collinear.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> r = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    >>> bool(np.allclose(kabsch(a, a @ r.T + 5), r))
    True
    """
    p = reference - reference.mean(axis=0)
    q = current - current.mean(axis=0)
    u, _, vt = np.linalg.svd(p.T @ q)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def rigid_body_pitch(
    tracks: np.ndarray, up: int, *, forward: np.ndarray | None = None
) -> tuple[np.ndarray, dict[str, Any]]:
    """Head pitch from a rigid cluster of markers (Kabsch fit per frame).

    Parameters
    ----------
    tracks
        ``(time, marker, 3)`` positions, NaN where missing; ``marker >= 3``.
    up
        Index of the vertical axis.
    forward
        The head's forward axis in the reference frame (3-vector); default
        the horizontal direction of travel of the centroid.

    Returns
    -------
    pitch, info
        ``(time,)`` radians (NaN where fewer than three markers are seen) and
        ``{"reference_frame": int, "forward": [x, y, z], "rms_fit_m": float}``.
    """
    tracks = np.asarray(tracks, dtype=np.float64)
    if tracks.ndim != 3 or tracks.shape[1] < 3:
        raise ParameterError(
            f"a rigid-body head fit needs three or more markers, got {tracks.shape[1:2]}"
        )
    seen = np.all(np.isfinite(tracks), axis=2)  # (time, marker)
    full = np.flatnonzero(seen.all(axis=1))
    if full.size == 0:
        raise SchemaError("rigid-body head fit: no frame shows every head marker")
    ref_i = int(full[0])
    ref = tracks[ref_i]
    if forward is None:
        centre = np.nanmean(np.where(seen[..., None], tracks, np.nan), axis=1)
        ok = np.flatnonzero(np.all(np.isfinite(centre), axis=1))
        travel = centre[ok[-1]] - centre[ok[0]]
        travel[up] = 0.0
        if not np.linalg.norm(travel) > 0.2:
            raise NumericalError(
                "rigid-body head fit: the head moves less than 0.2 m over the trial, so its "
                "forward direction is unknown; name FRONT/BACK pairs with --head-markers"
            )
        forward = travel
    forward = np.asarray(forward, dtype=np.float64)
    forward = forward / np.linalg.norm(forward)
    n = tracks.shape[0]
    dirs = np.full((n, 3), np.nan)
    resid = []
    for i in range(n):
        m = seen[i]
        if m.sum() < 3:
            continue
        r = kabsch(ref[m], tracks[i, m])
        dirs[i] = r @ forward
        fitted = (ref[m] - ref[m].mean(0)) @ r.T + tracks[i, m].mean(0)
        resid.append(np.sqrt(np.mean(np.sum((fitted - tracks[i, m]) ** 2, axis=1))))
    pitch = np.full(n, np.nan)
    ok = np.all(np.isfinite(dirs), axis=1)
    pitch[ok] = pitch_of_vectors(dirs[ok], up)
    info = {
        "reference_frame": ref_i,
        "forward": [float(v) for v in forward],
        "rms_fit_m": float(np.median(resid)) if resid else float("nan"),
    }
    return pitch, info


def head_pitch(
    ds: Any,
    *,
    head_markers: str | Sequence[str] | None = None,
    subject: str | None = None,
) -> tuple[str, np.ndarray, dict[str, Any]]:
    """Head pitch of a marker or BVH trial: ``(clock, pitch rad, description)``.

    ``head_markers``: ``None`` (a preset, detected), ``"F/B,F/B"`` pairs or
    three or more names (rigid-body fit). The description holds ``method``
    (``pairs``/``rigid body``/``bvh joint``), ``preset``, ``markers``,
    ``subject`` and ``up_axis``; it is stored with the fit.
    """
    pts = bodypoints.points(ds, subject)
    if pts.kind == "joint":
        from .skeleton import rest_frame

        up, forward = rest_frame(ds)
    else:
        up = bodypoints.vertical_axis(pts)
    desc: dict[str, Any] = {"subject": pts.subject, "up_axis": "XYZ"[up]}
    if pts.kind == "joint" and head_markers is None:
        joint = pts.find(bodypoints.HEAD_JOINTS)
        if joint is None:
            raise SchemaError(f"the skeleton has no Head joint; joints: {', '.join(pts.labels)}")
        from .signals import head_pitch_from_bvh

        desc.update(method="bvh joint", markers=joint, preset="bvh", forward=forward.tolist())
        return pts.clock, head_pitch_from_bvh(ds, joint, up=up, forward=forward), desc
    if head_markers is None:
        preset, pairs = bodypoints.head_pairs(pts)
        cluster: list[str] = []
        desc["preset"] = preset
    else:
        pairs, cluster = bodypoints.parse_head_markers(head_markers)
        desc["preset"] = "user"
    if pairs:
        full = [(_label(pts, f), _label(pts, b)) for f, b in pairs]
        pitch = mean_pair_pitch([pts.track(f) - pts.track(b) for f, b in full], up)
        desc.update(method="pairs", markers=",".join(f"{f}/{b}" for f, b in full))
        return pts.clock, pitch, desc
    labels = [_label(pts, m) for m in cluster]
    tracks = np.stack([pts.track(m) for m in labels], axis=1)
    pitch, info = rigid_body_pitch(tracks, up)
    desc.update(method="rigid body", markers=",".join(labels), **info)
    return pts.clock, pitch, desc


def _label(pts: bodypoints.Points, name: str) -> str:
    found = pts.find([name])
    if found is None:
        pts.track(name)  # raises the error naming the subject's markers
    return str(found)
