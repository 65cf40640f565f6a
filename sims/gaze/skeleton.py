"""Forward kinematics of a skeleton stored in a ``gaze`` dataset (from BVH).

Independent of the BVH library: local Euler angles in each joint's own
channel order (intrinsic, ``R = R1 R2 R3``) are composed down the hierarchy
with :mod:`scipy.spatial.transform`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from cgstore.formats.errors import FormatError
from scipy.spatial.transform import Rotation


def local_rotations(ds: Any) -> list[Rotation]:
    """Per joint, the local rotation of every frame (a stacked :class:`Rotation`)."""
    orders = [str(o) for o in ds["joint_rotation_order"].values]
    angles = np.asarray(ds["joint_rotation"].values, dtype=np.float64)
    out = []
    for k, order in enumerate(orders):
        if order:
            out.append(Rotation.from_euler(order.upper(), angles[:, k, : len(order)]))
        else:
            out.append(Rotation.identity(angles.shape[0]))
    return out


def forward_kinematics(ds: Any) -> tuple[np.ndarray, list[Rotation]]:
    """World positions and rotations of every joint.

    Parameters
    ----------
    ds
        A ``gaze`` dataset with ``joint``, ``joint_parent``,
        ``joint_rotation_order``, ``joint_rotation`` and ``joint_local_position``.

    Returns
    -------
    positions, rotations
        ``(time_bvh, joint, 3)`` world positions (the dataset's length unit)
        and one stacked world :class:`~scipy.spatial.transform.Rotation` per joint.
    """
    names = [str(n) for n in ds["joint"].values]
    parents = [str(p) for p in ds["joint_parent"].values]
    index = {n: i for i, n in enumerate(names)}
    local_r = local_rotations(ds)
    local_p = np.asarray(ds["joint_local_position"].values, dtype=np.float64)
    world_p = np.empty_like(local_p)
    world_r: list[Rotation | None] = [None] * len(names)
    for k, parent in enumerate(parents):
        if parent == "":
            world_p[:, k] = local_p[:, k]
            world_r[k] = local_r[k]
            continue
        j = index.get(parent)
        if j is None or world_r[j] is None:
            raise FormatError(
                f"joint {names[k]!r}: parent {parent!r} must come before it in the joint list"
            )
        world_p[:, k] = world_p[:, j] + world_r[j].apply(local_p[:, k])
        world_r[k] = world_r[j] * local_r[k]
    return world_p, world_r  # type: ignore[return-value]


def joint_pitch(
    ds: Any, joint: str, *, forward: tuple[float, float, float] = (0, 0, 1), up: int = 1
) -> np.ndarray:
    """Pitch of a joint's forward axis in world space, radians, positive looking down.

    Parameters
    ----------
    joint
        Joint name (e.g. ``"Head"``).
    forward
        The joint's forward axis in its own frame (BVH characters usually face +Z).
    up
        Index of the world's vertical axis (BVH: 1 = Y up).
    """
    names = [str(n) for n in ds["joint"].values]
    if joint not in names:
        raise FormatError(f"no joint {joint!r}; joints: {', '.join(names)}")
    _, rots = forward_kinematics(ds)
    f = rots[names.index(joint)].apply(np.asarray(forward, dtype=np.float64))
    horiz = np.delete(f, up, axis=1)
    return np.arctan2(-f[:, up], np.hypot(horiz[:, 0], horiz[:, 1]))


_LATERAL = ("upleg", "hipjoint", "hip", "thigh", "shoulder", "arm", "eye", "collar")


def rest_frame(ds: Any) -> tuple[int, np.ndarray]:
    """Vertical axis and forward direction of a skeleton's rest pose (all rotations zero).

    Up is the axis along which the ``Head`` joint sits farthest from the
    root, pointing to the head (without a head joint: +Y); forward is
    ``up x right``, *right* pointing from a left joint to its right twin
    (``LeftUpLeg``/``RightUpLeg``, hips, shoulders, eyes). In the rest pose
    every world rotation is the identity, so this is also a joint's forward
    axis in its own frame. Without left/right twins
    the BVH convention (+Z forward) is assumed.

    Returns
    -------
    up, forward
        Axis index (0, 1, 2) and a unit 3-vector.
    """
    from .bodypoints import normalise, sided

    names = [str(n) for n in ds["joint"].values]
    parents = [str(p) for p in ds["joint_parent"].values]
    offsets = np.asarray(ds["joint_offset"].values, dtype=np.float64)
    rest = np.zeros_like(offsets)
    for k, parent in enumerate(parents):
        rest[k] = offsets[k] + (rest[names.index(parent)] if parent in names else 0.0)
    norm = {normalise(n): i for i, n in enumerate(names)}
    up, sign = 1, 1.0  # BVH convention: Y up
    if "head" in norm:
        v = rest[norm["head"]] - rest[0]
        if np.linalg.norm(v) > 0:
            up = int(np.argmax(np.abs(v)))
            sign = float(np.sign(v[up]))
    up_vec = np.zeros(3)
    up_vec[up] = sign
    for left, right in zip(sided("left", _LATERAL), sided("right", _LATERAL), strict=True):
        if left in norm and right in norm:
            lateral = rest[norm[right]] - rest[norm[left]]
            lateral[up] = 0.0
            if np.linalg.norm(lateral) > 0:
                fwd = np.cross(up_vec, lateral)
                return up, fwd / np.linalg.norm(fwd)
    fwd = np.zeros(3)
    fwd[2 if up != 2 else 0] = 1.0
    return up, fwd
