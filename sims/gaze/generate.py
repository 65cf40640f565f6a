"""Generated head/eye curves as a ``gaze`` dataset with a skeleton that a BVH file can carry.

The skeleton (BVH convention: Y up, the character faces +Z, centimetres in
the file, metres in the dataset; the model's ground plane x, y and height z
map to BVH Z, X and Y)::

    Hips (root: Xposition Yposition Zposition Yrotation Xrotation Zrotation)
      Spine -> Neck -> Head -> LeftEye, RightEye   (Zrotation Xrotation Yrotation)

Rotations: ``Hips`` turns by the walking direction (Y) and pitches by the
body angle ``theta_B`` about its turned X axis; ``Head`` by
``theta_H(t)`` (local X rotation: positive turns +Z downwards, i.e. looks
down); each eye by ``theta_E(t)`` relative to the head. So the head's world
pitch is ``theta_B + theta_H`` and the gaze pitch ``theta_B + theta_H +
theta_E``, as in Eq. 3. The root moves along the path (+Z) and rises with
the ground (stairs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .model import Generated

if TYPE_CHECKING:
    import xarray as xr

#: joint, parent, offset (m), channels
SKELETON = (
    ("Hips", "", (0.0, 0.95, 0.0), "Xposition Yposition Zposition Yrotation Xrotation Zrotation"),
    ("Spine", "Hips", (0.0, 0.25, 0.0), "Zrotation Xrotation Yrotation"),
    ("Neck", "Spine", (0.0, 0.30, 0.0), "Zrotation Xrotation Yrotation"),
    ("Head", "Neck", (0.0, 0.10, 0.02), "Zrotation Xrotation Yrotation"),
    ("LeftEye", "Head", (0.032, 0.07, 0.08), "Zrotation Xrotation Yrotation"),
    ("RightEye", "Head", (-0.032, 0.07, 0.08), "Zrotation Xrotation Yrotation"),
)
END_SITES = {"LeftEye": (0.0, 0.0, 0.02), "RightEye": (0.0, 0.0, 0.02)}


def skeleton_variables(gen: Generated) -> dict[str, Any]:
    """The BVH-ready skeleton variables (``time_bvh`` = the generated clock)."""
    names = [j[0] for j in SKELETON]
    nj, nf = len(names), gen.time_s.size
    rot = np.zeros((nf, nj, 3))
    # root: Y X Z (yaw, then body pitch about the turned X axis); others Z X Y: index 1 is X
    rot[:, 0, 0] = gen.heading_rad
    rot[:, 0, 1] = gen.character.theta_b_rad
    rot[:, names.index("Head"), 1] = gen.head_pitch
    rot[:, names.index("LeftEye"), 1] = gen.eye_pitch
    rot[:, names.index("RightEye"), 1] = gen.eye_pitch
    offsets = np.array([j[2] for j in SKELETON])
    local = np.broadcast_to(offsets, (nf, nj, 3)).copy()
    # world (x forward, y left, z up) -> BVH (Z, X, Y): a cyclic permutation, same handedness
    local[:, 0, 2] = gen.xy_m[:, 0]
    local[:, 0, 0] = gen.xy_m[:, 1]
    local[:, 0, 1] = offsets[0, 1] + gen.ground_m
    end = np.array([END_SITES.get(n, (np.nan,) * 3) for n in names], dtype=float)
    return {
        "joint": (("joint",), np.asarray(names, str), {}),
        "joint_parent": (("joint",), np.asarray([j[1] for j in SKELETON], str), {}),
        "joint_channels": (("joint",), np.asarray([j[3] for j in SKELETON], str), {}),
        "joint_rotation_order": (("joint",), np.asarray(["YXZ"] + ["ZXY"] * (nj - 1), str), {}),
        "joint_offset": (("joint", "space"), offsets, {"units": "m"}),
        "joint_end_offset": (("joint", "space"), end, {"units": "m"}),
        "joint_rotation": (("time_bvh", "joint", "rotation"), rot, {"units": "rad"}),
        "joint_local_position": (("time_bvh", "joint", "space"), local, {"units": "m"}),
    }


def to_dataset(gen: Generated, *, trial: str = "generated") -> xr.Dataset:
    """A ``gaze`` dataset of generated curves: head/eye pitch, cycles, obstacles, skeleton.

    Streams ``mocap`` (``head_pitch``), ``eye`` (``eye_pitch``) and ``bvh``
    (skeleton) share the generated clock; all parameters are attributes.
    """
    from cgstore.formats.schemas import gaze

    t = gen.time_s
    obstacles = np.array([o.position for o in gen.obstacles], float).reshape(-1, 3)
    c = gen.cycles
    variables: dict[str, Any] = {
        "head_pitch": gen.head_pitch,
        "eye_pitch": gen.eye_pitch,
        "path_position": (("time_mocap",), gen.along_m, {"units": "m", "long_name": "arc length"}),
        "path_point": (
            ("time_mocap", "space"),
            np.column_stack([gen.xy_m, gen.ground_m]),
            {"units": "m", "long_name": "ground point under the character (x, y, z up)"},
        ),
        "path_heading": (("time_mocap",), gen.heading_rad, {"units": "rad"}),
        "ground_height": (("time_mocap",), gen.ground_m, {"units": "m"}),
        "cycle_start": c.start,
        "cycle_end": c.end,
        "cycle_theta_g": (("cycle",), gen.theta_g, {"units": "rad"}),
        "cycle_distance": (("cycle",), gen.distance_m, {"units": "m"}),
        "cycle_theta_hmax": (("cycle",), gen.head_peak, {"units": "rad"}),
        "obstacle_position": obstacles if obstacles.size else None,
        "obstacle_saliency": (
            (("obstacle",), np.array([o.saliency for o in gen.obstacles]), {})
            if obstacles.size
            else None
        ),
    }
    variables.update(skeleton_variables(gen))
    ch = gen.character
    ds = gaze.from_numpy(
        {"mocap": t, "eye": t, "bvh": t},
        variables,
        trial=trial,
        source_file="",
        device="generated (sims.gaze.model)",
        reader="cgstore.sims.gaze.generate",
        scene=gen.scene.name,
        theta_vmax_rad=gen.scene.theta_vmax_rad,
        step_time_s=gen.scene.step_time_s,
        speed_m_s=gen.scene.speed_m_s,
        alpha=ch.alpha,
        sigma_h_s=ch.sigma_h_s,
        sigma_e_s=ch.sigma_e_s,
        t_e_s=ch.t_e_s,
        eye_height_m=ch.eye_height_m,
        theta_b_rad=ch.theta_b_rad,
        beta_m_per_rad=ch.beta_m_per_rad,
        attention=gen.attention.choice,
        bvh_units="cm",
    )
    rate = 1.0 / (t[1] - t[0]) if t.size > 1 else 0.0
    for dim in ("time_mocap", "time_eye", "time_bvh"):
        ds[dim].attrs.update(rate_hz=rate, n_gaps=0, max_gap_s=0.0)
    if t.size > 1:
        ds["time_bvh"].attrs["frame_time_s"] = float(t[1] - t[0])
    return ds
