"""ParaView export of gaze trials: markers, head and gaze directions and obstacles over time.

One frame per exported motion-capture sample (``time_mocap``), in every
format of :mod:`cgstore.formats.paraview` (no VTK code here: this module only
says what a frame holds). Each frame holds

- the markers seen in that frame (occluded ones, NaN in the store, are left
  out), with their ``marker_index`` and ``label`` (text; in ``.pvd`` only);
- a ``head`` point at the centroid of the Plug-in Gait head markers
  (LFHD, RFHD, LBHD, RBHD) with the vectors ``head_direction`` (back-to-front
  axis of the head) and ``gaze_direction`` (the head axis turned by the
  eye-in-head pitch and yaw, when the trial has an eye stream);
- the obstacles (``obstacle_position``) as points.

Point data ``role`` tells them apart (0 marker, 1 head, 2 obstacle). The eye
stream has its own clock; for export only, eye angles are linearly
interpolated onto the motion-capture clock (NaN stays NaN: no gaze vector is
drawn there, ``gaze_valid`` = 0). The store itself is never resampled.
Positions are in metres, in the store's frame (z up for C3D).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .paraview import Frame, register_kind
from .store import open_h5

HEAD_FRONT = ("LFHD", "RFHD")
HEAD_BACK = ("LBHD", "RBHD")
ROLE_MARKER, ROLE_HEAD, ROLE_OBSTACLE = 0, 1, 2


def _strings(values: Any) -> list[str]:
    return [v.decode() if isinstance(v, bytes) else str(v) for v in np.asarray(values).ravel()]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-12, v / n, np.nan)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of vectors ``v`` about unit ``axis`` by ``angle`` [rad] (row-wise)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, -1, keepdims=True) * (1 - c)


def head_and_gaze(
    positions: np.ndarray,
    labels: list[str],
    t_mocap: np.ndarray,
    t_eye: np.ndarray | None = None,
    eye_pitch: np.ndarray | None = None,
    eye_yaw: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Head centre, head direction and gaze direction per mocap frame.

    Parameters
    ----------
    positions
        (time, marker, 3) marker positions [m], NaN where occluded.
    labels
        Marker labels.
    t_mocap
        (time,) mocap clock [s].
    t_eye, eye_pitch, eye_yaw
        Eye clock [s] and eye-in-head angles [rad] (pitch positive looking down,
        yaw positive to the left), optional.

    Returns
    -------
    centre, head_dir, gaze_dir
        (time, 3) each; NaN where the head markers (or eye angles) are missing.

    Examples
    --------
    >>> p = np.array([[[0.1, 0.05, 1.7], [0.1, -0.05, 1.7], [-0.1, 0.05, 1.7],
    ...                [-0.1, -0.05, 1.7]]])
    >>> c, h, g = head_and_gaze(p, ["LFHD", "RFHD", "LBHD", "RBHD"], np.zeros(1),
    ...                         np.zeros(1), np.array([np.pi / 2]))
    >>> np.round(h, 6).tolist(), np.round(g, 6).tolist()
    ([[1.0, 0.0, 0.0]], [[0.0, 0.0, -1.0]])
    """
    index = {name: i for i, name in enumerate(labels)}
    n = len(t_mocap)
    nan3 = np.full((n, 3), np.nan)
    if not all(m in index for m in HEAD_FRONT + HEAD_BACK):
        return nan3, nan3, nan3
    lf, rf, lb, rb = (
        positions[:, index[m]].astype(np.float64)
        for m in HEAD_FRONT[:1] + HEAD_FRONT[1:] + HEAD_BACK[:1] + HEAD_BACK[1:]
    )
    centre = (lf + rf + lb + rb) / 4
    forward = _unit((lf + rf) / 2 - (lb + rb) / 2)
    left = (lf + lb) / 2 - (rf + rb) / 2
    left = _unit(left - np.sum(left * forward, -1, keepdims=True) * forward)  # exactly lateral
    if t_eye is None or eye_pitch is None:
        return centre, forward, nan3
    pitch = np.interp(t_mocap, t_eye, eye_pitch, left=np.nan, right=np.nan)
    yaw = (
        np.zeros(n)
        if eye_yaw is None
        else np.interp(t_mocap, t_eye, eye_yaw, left=np.nan, right=np.nan)
    )
    up = _unit(np.cross(forward, left))
    gaze = _rotate(forward, left, pitch)  # positive pitch turns the gaze downwards
    gaze = _rotate(gaze, up, yaw)
    return centre, forward, _unit(gaze)


def gaze_frames(path: Path, group: str, frames: list[int]) -> Iterator[Frame]:
    """Frames of a gaze trial (see module docs), one per exported mocap sample."""
    with open_h5(path) as f:
        g = f[group]
        labels = _strings(g["marker"][...])
        t = g["time_mocap"][...].astype(np.float64)
        eye = {
            k: g[k][...].astype(np.float64) for k in ("time_eye", "eye_pitch", "eye_yaw") if k in g
        }
        obstacles = (
            g["obstacle_position"][...].astype(np.float64)
            if "obstacle_position" in g
            else np.zeros((0, 3))
        )
        # only the exported frames are read (a long trial never loads whole)
        positions = np.stack([g["marker_position"][i] for i in frames])
    centre, head_dir, gaze_dir = head_and_gaze(
        positions, labels, t[frames], eye.get("time_eye"), eye.get("eye_pitch"), eye.get("eye_yaw")
    )
    for k_frame, i in enumerate(frames):
        frame_pos = positions[k_frame]
        seen = np.flatnonzero(np.isfinite(frame_pos).all(axis=1))
        pts = [frame_pos[seen].astype(np.float64)]
        role = [np.full(len(seen), ROLE_MARKER, np.int32)]
        names = [labels[j] for j in seen]
        index = [seen.astype(np.int32)]
        hd = [np.zeros((len(seen), 3))]
        gd = [np.zeros((len(seen), 3))]
        gv = [np.zeros(len(seen), np.int32)]
        if np.isfinite(centre[k_frame]).all():
            pts.append(centre[k_frame][None])
            role.append(np.array([ROLE_HEAD], np.int32))
            names.append("head")
            index.append(np.array([-1], np.int32))
            hd.append(np.nan_to_num(head_dir[k_frame][None]))
            ok = bool(np.isfinite(gaze_dir[k_frame]).all())
            gd.append(gaze_dir[k_frame][None] if ok else np.zeros((1, 3)))
            gv.append(np.array([int(ok)], np.int32))
        for k, ob in enumerate(obstacles):
            pts.append(ob[None])
            role.append(np.array([ROLE_OBSTACLE], np.int32))
            names.append(f"obstacle_{k}")
            index.append(np.array([-1], np.int32))
            hd.append(np.zeros((1, 3)))
            gd.append(np.zeros((1, 3)))
            gv.append(np.zeros(1, np.int32))
        data = {
            "role": np.concatenate(role),
            "marker_index": np.concatenate(index),
            "head_direction": np.concatenate(hd).astype(np.float32),
            "gaze_direction": np.concatenate(gd).astype(np.float32),
            "gaze_valid": np.concatenate(gv),
        }
        points = np.concatenate(pts).astype(np.float32)
        yield Frame(i, float(t[i]), points, data, {"label": names})


register_kind("gaze", gaze_frames, clock="time_mocap", requires=("time_mocap", "marker_position"))
