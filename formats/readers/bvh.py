"""BVH motion files: reader through ``bvhio`` (checked first, so it never hangs) and a writer.

``bvhio`` loops forever on an empty file, on a hierarchy cut short, and on a
MOTION section with fewer lines than its ``Frames:`` line declares. Every
file is therefore scanned here first (:func:`scan_bvh`): the hierarchy must
be complete, each frame line must hold exactly one value per channel, and
there must be as many frame lines as declared. Only then does ``bvhio``
build the hierarchy, whose world positions are stored.

What lands in the ``gaze`` trial (stream ``bvh``, ``time_bvh = i * Frame Time``)
-----------------------------------------------------------------------------
``joint``
    joint names in file (depth-first) order.
``joint_parent`` ``(joint)``, ``joint_channels`` ``(joint)``, ``joint_rotation_order`` ``(joint)``
    the parent's name (``""`` for the root), the channel list, and the order
    of the rotation channels, e.g. ``"ZXY"``; orders may differ per joint.
``joint_offset`` ``(joint, space)``, ``joint_end_offset`` ``(joint, space)``
    rest offsets and End Site offsets (NaN where a joint has no End Site), m.
``joint_rotation`` ``(time_bvh, joint, rotation)``
    local Euler angles in radians, in that joint's channel order (index 0 is
    the first rotation channel); intrinsic rotations, ``R = R1 R2 R3``.
``joint_local_position`` ``(time_bvh, joint, space)``
    local translation: the offset, replaced by position channels where the
    joint has them (m).
``joint_position`` ``(time_bvh, joint, space)``
    world positions from ``bvhio`` (m).

Lengths: BVH has no unit; ``units`` (default ``cm``; also ``mm``, ``m``,
``in``, ``dm`` and ``cmu``, the CMU database's 1/0.45 inch) says what the
file uses and everything is stored in metres (``bvh_units`` attribute keeps
it for the writer). The rest pose's height is kept as ``body_height_m`` with
its ``up_axis``; a height outside 0.5-2.5 m gives a ``UserWarning`` (and the
``units_check`` attribute) naming the ``units=`` that give a plausible one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from . import _gaze_common as common

if TYPE_CHECKING:
    import xarray as xr

#: Metres per BVH length unit. ``cmu``: the CMU motion-capture database's BVH
#: conversions, whose unit is the ASF "length 0.45" convention (1/0.45 inch).
LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254, "dm": 0.1, "cmu": 0.0254 / 0.45}
#: Plausible standing height of a human skeleton (m); outside it the unit is suspect.
PLAUSIBLE_HEIGHT_M = (0.5, 2.5)
CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass
class BvhJoint:
    """One joint of a scanned hierarchy."""

    name: str
    parent: int
    offset: tuple[float, float, float]
    channels: list[str]
    end_offset: tuple[float, float, float] | None = None
    children: list[int] = field(default_factory=list)

    @property
    def rotation_order(self) -> str:
        return "".join(c[0] for c in self.channels if c.endswith("rotation"))


@dataclass
class BvhScan:
    """The structure and motion of a BVH file, checked."""

    joints: list[BvhJoint]
    frames: int
    frame_time: float
    motion: np.ndarray  # (frames, channels) in file units / degrees


def _length_scale(units: str) -> float:
    try:
        return LENGTH_UNITS[str(units).lower()]
    except KeyError:
        raise FormatError(
            f"BVH length unit {units!r}: expected one of {', '.join(LENGTH_UNITS)}"
        ) from None


def rest_height(joints: list[BvhJoint]) -> tuple[float, int]:
    """Height of the rest pose (file units) and its vertical axis index.

    Rest pose: every rotation zero, so world positions are sums of offsets
    (end sites included). Up is the axis along which a ``Head`` joint sits
    farthest from the root, else Y (the BVH convention); the height is the
    extent of all points along it.
    """
    pos: list[np.ndarray] = []
    ends: list[np.ndarray] = []
    for j in joints:
        p = np.asarray(j.offset, float) + (pos[j.parent] if j.parent >= 0 else 0.0)
        pos.append(p)
        if j.end_offset is not None:
            ends.append(p + np.asarray(j.end_offset, float))
    pts = np.asarray(pos + ends)
    up = 1
    for j, p in zip(joints, pos, strict=True):
        if j.name.lower() == "head" and np.any(p - pos[0]):
            up = int(np.argmax(np.abs(p - pos[0])))
    return float(pts[:, up].max() - pts[:, up].min()), up


def units_check(height_file: float, units: str) -> str:
    """``""`` when the skeleton's height in ``units`` is plausible, else what to do about it."""
    lo, hi = PLAUSIBLE_HEIGHT_M
    height = height_file * LENGTH_UNITS[units]
    if lo <= height <= hi or height_file <= 0:
        return ""
    fits = [
        f"units={u} ({height_file * s:.2f} m)"
        for u, s in LENGTH_UNITS.items()
        if lo <= height_file * s <= hi
    ]
    return f"the skeleton is {height:.2f} m tall in units={units}, outside {lo}-{hi} m; " + (
        f"--option {' or '.join(fits)} gives a plausible height" if fits else "check the file"
    )


def scan_bvh(path: Path) -> BvhScan:
    """Check a BVH file completely (never hangs) and return its structure and motion.

    Raises
    ------
    FormatError
        Empty file, a hierarchy that is malformed or cut short, a MOTION
        section missing, a frame line with the wrong number of values, or
        fewer frame lines than ``Frames:`` declares.
    """
    text = common.open_text(path)
    lines = text.splitlines()
    pos = 0

    def next_tokens() -> tuple[int, list[str]]:
        nonlocal pos
        while pos < len(lines):
            pos += 1
            toks = lines[pos - 1].split()
            if toks:
                return pos, toks
        raise FormatError(f"{path}: the file ends inside the HIERARCHY section (line {pos})")

    if not any(line.strip() for line in lines):
        raise FormatError(f"{path}: the file is empty, expected a BVH file starting with HIERARCHY")
    ln, toks = next_tokens()
    if toks != ["HIERARCHY"]:
        raise FormatError(f"{path}: line {ln}: expected 'HIERARCHY', found {' '.join(toks)!r}")
    joints: list[BvhJoint] = []

    def parse_offset(kind: str) -> tuple[float, float, float]:
        ln, toks = next_tokens()
        if toks[0] != "OFFSET" or len(toks) != 4:
            raise FormatError(f"{path}: line {ln}: expected 'OFFSET x y z' for {kind}")
        try:
            return (float(toks[1]), float(toks[2]), float(toks[3]))
        except ValueError:
            raise FormatError(f"{path}: line {ln}: OFFSET values must be numbers") from None

    def parse_joint(name: str, parent: int) -> None:
        ln, toks = next_tokens()
        if toks != ["{"]:
            raise FormatError(f"{path}: line {ln}: expected '{{' after joint {name!r}")
        offset = parse_offset(f"joint {name!r}")
        ln, toks = next_tokens()
        if toks[0] != "CHANNELS":
            raise FormatError(f"{path}: line {ln}: expected CHANNELS for joint {name!r}")
        try:
            count = int(toks[1])
        except (IndexError, ValueError):
            raise FormatError(f"{path}: line {ln}: CHANNELS needs a count") from None
        channels = toks[2:]
        if count != len(channels):
            raise FormatError(
                f"{path}: line {ln}: joint {name!r} declares {count} channels, "
                f"lists {len(channels)}"
            )
        bad = [c for c in channels if c not in CHANNELS]
        if bad:
            raise FormatError(f"{path}: line {ln}: unknown channel(s) {bad} for joint {name!r}")
        index = len(joints)
        joints.append(BvhJoint(name, parent, offset, channels))
        if parent >= 0:
            joints[parent].children.append(index)
        while True:
            ln, toks = next_tokens()
            if toks[0] == "JOINT" and len(toks) == 2:
                parse_joint(toks[1], index)
            elif toks[0] == "End":
                ln2, t2 = next_tokens()
                if t2 != ["{"]:
                    raise FormatError(f"{path}: line {ln2}: expected '{{' after End Site")
                joints[index].end_offset = parse_offset(f"the End Site of {name!r}")
                ln2, t2 = next_tokens()
                if t2 != ["}"]:
                    raise FormatError(f"{path}: line {ln2}: expected '}}' closing the End Site")
            elif toks == ["}"]:
                return
            else:
                raise FormatError(
                    f"{path}: line {ln}: expected JOINT, End Site or '}}' in joint {name!r}, "
                    f"found {' '.join(toks)!r}"
                )

    ln, toks = next_tokens()
    if toks[0] != "ROOT" or len(toks) != 2:
        raise FormatError(f"{path}: line {ln}: expected 'ROOT <name>', found {' '.join(toks)!r}")
    parse_joint(toks[1], -1)
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise FormatError(f"{path}: joint names must be unique, found duplicates {dup}")
    rest = [(i, lines[i].split()) for i in range(pos, len(lines)) if lines[i].strip()]
    if not rest or rest[0][1] != ["MOTION"]:
        raise FormatError(f"{path}: expected a MOTION section after the hierarchy")
    if len(rest) < 3:
        raise FormatError(f"{path}: the MOTION section needs 'Frames:' and 'Frame Time:' lines")
    (l1, t1), (l2, t2) = rest[1], rest[2]
    if t1[0] != "Frames:" or len(t1) != 2:
        raise FormatError(f"{path}: line {l1 + 1}: expected 'Frames: N', found {' '.join(t1)!r}")
    if t2[:2] != ["Frame", "Time:"] or len(t2) != 3:
        raise FormatError(
            f"{path}: line {l2 + 1}: expected 'Frame Time: dt', found {' '.join(t2)!r}"
        )
    try:
        frames = int(t1[1])
        frame_time = float(t2[2])
    except ValueError:
        raise FormatError(f"{path}: bad frame count or frame time ({t1[1]!r}, {t2[2]!r})") from None
    if frames < 0 or not frame_time > 0:
        raise FormatError(
            f"{path}: Frames must be >= 0 and Frame Time > 0, found {frames}, {frame_time}"
        )
    body = rest[3:]
    if len(body) < frames:
        raise FormatError(
            f"{path}: the MOTION section declares {frames} frames but holds {len(body)} frame "
            "lines (the file is truncated)"
        )
    n_channels = sum(len(j.channels) for j in joints)
    motion = np.empty((frames, n_channels))
    for k, (i, toks) in enumerate(body[:frames]):
        if len(toks) != n_channels:
            raise FormatError(
                f"{path}: line {i + 1} (frame {k}): {len(toks)} values, expected {n_channels} "
                "(one per channel)"
            )
        try:
            motion[k] = [float(v) for v in toks]
        except ValueError:
            raise FormatError(f"{path}: line {i + 1} (frame {k}): values must be numbers") from None
    return BvhScan(joints, frames, frame_time, motion)


def _world_positions_bvhio(path: Path, names: list[str], frames: int) -> np.ndarray:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PendingDeprecationWarning)  # PyGLM's "import glm"
        import bvhio

    import tempfile

    raw = path.read_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        target = path
        if raw[:3] == b"\xef\xbb\xbf" or raw[:2] == b"\x1f\x8b":
            # bvhio reads plain text only: hand it the checked text without BOM / gzip
            target = Path(tmp) / "clean.bvh"
            target.write_text(common.open_text(path))
        try:
            root = bvhio.readAsHierarchy(str(target))
        except Exception as exc:  # bvhio raises SyntaxError, ValueError, KeyError ...
            raise FormatError(
                f"{path}: bvhio cannot read it ({type(exc).__name__}: {exc})"
            ) from None
    by_name = {j.Name: j for j, _, _ in root.layout()}
    order = [by_name[n] for n in names]
    out = np.empty((frames, len(names), 3))
    for f in range(frames):
        root.loadPose(f)
        for k, j in enumerate(order):
            p = j.PositionWorld
            out[f, k] = (p.x, p.y, p.z)
    return out


def read_bvh_trial(path: Path, *, units: str = "cm", trial: str | None = None) -> xr.Dataset:
    """Read a BVH file into a ``gaze`` dataset (stream ``bvh``); see the module docstring."""
    from ..schemas import gaze

    path = Path(path)
    scale = _length_scale(units)
    scan = scan_bvh(path)
    joints = scan.joints
    nj, nf = len(joints), scan.frames
    rotation = np.zeros((nf, nj, 3))
    local = np.empty((nf, nj, 3))
    col = 0
    for k, j in enumerate(joints):
        local[:, k] = j.offset
        r = 0
        for ch in j.channels:
            values = scan.motion[:, col]
            col += 1
            if ch.endswith("position"):
                local[:, k, "XYZ".index(ch[0])] = values
            else:
                rotation[:, k, r] = np.radians(values)
                r += 1
    world = _world_positions_bvhio(path, [j.name for j in joints], nf) if nf else local * 0
    height, up = rest_height(joints)
    units_note = units_check(height, str(units).lower())
    if units_note:
        import warnings

        warnings.warn(f"{path}: {units_note}", UserWarning, stacklevel=2)
    end = np.array([j.end_offset if j.end_offset else (np.nan,) * 3 for j in joints], float)
    t = np.arange(nf) * scan.frame_time
    variables = {
        "joint": (("joint",), gaze.as_string_array([j.name for j in joints]), {}),
        "joint_parent": (
            ("joint",),
            np.asarray([joints[j.parent].name if j.parent >= 0 else "" for j in joints], str),
            {},
        ),
        "joint_channels": (("joint",), np.asarray([" ".join(j.channels) for j in joints], str), {}),
        "joint_rotation_order": (
            ("joint",),
            np.asarray([j.rotation_order for j in joints], str),
            {"long_name": "rotation channel order (intrinsic)"},
        ),
        "joint_offset": (
            ("joint", "space"),
            np.asarray([j.offset for j in joints]) * scale,
            {"units": "m"},
        ),
        "joint_end_offset": (("joint", "space"), end * scale, {"units": "m"}),
        "joint_rotation": (
            ("time_bvh", "joint", "rotation"),
            rotation,
            {"units": "rad", "long_name": "local Euler angles in the joint's channel order"},
        ),
        "joint_local_position": (("time_bvh", "joint", "space"), local * scale, {"units": "m"}),
        "joint_position": (
            ("time_bvh", "joint", "space"),
            world * scale,
            {"units": "m", "long_name": "world joint positions (bvhio)"},
        ),
    }
    from importlib.metadata import version

    ds = gaze.from_numpy(
        {"bvh": t},
        variables,
        trial=trial or common.trial_name(path),
        source_file=str(path),
        device="skeleton animation (BVH)",
        reader=f"cgstore.formats.readers.bvh (bvhio {version('bvhio')})",
        bvh_units=str(units),
        body_height_m=height * scale,
        up_axis="XYZ"[up],
        units_check=units_note or "plausible",
    )
    info = {
        "rate_hz": 1.0 / scan.frame_time,
        "frame_time_s": scan.frame_time,
        "source_file": str(path),
        "n_gaps": 0,
        "max_gap_s": 0.0,
        "duration_s": float(t[-1]) if nf else 0.0,
    }
    return common.annotate_clocks(ds, {"bvh": info})


def read_bvh(path: Path, **options: Any) -> dict[str, Any]:
    """Registry entry: ``{"/gaze/<trial>": dataset}``."""
    ds = read_bvh_trial(path, **options)
    return {f"/gaze/{ds.attrs['trial']}": ds}


# --------------------------------------------------------------------------- writer


def _fmt(v: float, precision: int) -> str:
    s = f"{v:.{precision}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def bvh_text(ds: Any, *, units: str | None = None, precision: int = 6) -> str:
    """The BVH text of a dataset holding a skeleton (the variables the reader produces).

    Needs ``joint``, ``joint_parent``, ``joint_channels``, ``joint_offset``,
    ``joint_rotation`` and ``time_bvh``; ``joint_local_position`` (for
    position channels) and ``joint_end_offset`` are used when present
    (a leaf without an End Site gets a zero one).
    """
    needed = ["joint", "joint_parent", "joint_channels", "joint_offset", "joint_rotation"]
    missing = [v for v in needed if v not in ds.variables]
    if "time_bvh" not in ds.dims:
        missing.append("time_bvh")
    if missing:
        raise FormatError(f"cannot write BVH: the dataset lacks {', '.join(missing)}")
    scale = _length_scale(units or ds.attrs.get("bvh_units", "cm"))
    names = [str(n) for n in ds["joint"].values]
    parents = [str(p) for p in ds["joint_parent"].values]
    channels = [str(c).split() for c in ds["joint_channels"].values]
    offset = np.asarray(ds["joint_offset"].values, float) / scale
    end = (
        np.asarray(ds["joint_end_offset"].values, float) / scale
        if "joint_end_offset" in ds
        else np.full_like(offset, np.nan)
    )
    rot = np.degrees(np.asarray(ds["joint_rotation"].values, float))
    nf = rot.shape[0]
    local = (
        np.asarray(ds["joint_local_position"].values, float) / scale
        if "joint_local_position" in ds
        else np.broadcast_to(offset, (nf, *offset.shape))
    )
    index = {n: i for i, n in enumerate(names)}
    roots = [i for i, p in enumerate(parents) if p == ""]
    if len(roots) != 1:
        raise FormatError(
            f"cannot write BVH: expected one root joint (empty parent), found {len(roots)}"
        )
    children: dict[int, list[int]] = {i: [] for i in range(len(names))}
    for i, p in enumerate(parents):
        if p:
            if p not in index:
                raise FormatError(f"cannot write BVH: joint {names[i]!r} has unknown parent {p!r}")
            children[index[p]].append(i)
    out: list[str] = ["HIERARCHY"]
    order: list[int] = []

    def write(i: int, depth: int) -> None:
        pad = "  " * depth
        out.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {names[i]}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET " + " ".join(_fmt(v, precision) for v in offset[i]))
        out.append(f"{pad}  CHANNELS {len(channels[i])} {' '.join(channels[i])}".rstrip())
        order.append(i)
        for c in children[i]:
            write(c, depth + 1)
        if not children[i] or np.all(np.isfinite(end[i])):
            e = end[i] if np.all(np.isfinite(end[i])) else np.zeros(3)
            out.append(f"{pad}  End Site")
            out.append(pad + "  {")
            out.append(f"{pad}    OFFSET " + " ".join(_fmt(v, precision) for v in e))
            out.append(pad + "  }")
        out.append(pad + "}")

    write(roots[0], 0)
    t = np.asarray(ds["time_bvh"].values, float)
    dt = float(ds["time_bvh"].attrs.get("frame_time_s", 0.0)) or (
        float(np.median(np.diff(t))) if t.size > 1 else 1.0 / 30.0
    )
    out += ["MOTION", f"Frames: {nf}", f"Frame Time: {dt:.7g}"]
    for f in range(nf):
        row: list[str] = []
        for i in order:
            r = 0
            for ch in channels[i]:
                if ch.endswith("position"):
                    row.append(_fmt(local[f, i, "XYZ".index(ch[0])], precision))
                else:
                    row.append(_fmt(rot[f, i, r], precision))
                    r += 1
        out.append(" ".join(row))
    return "\n".join(out) + "\n"


def write_bvh(
    path: Path,
    datasets: Mapping[str, Any],
    *,
    overwrite: bool = False,
    group: str | None = None,
    units: str | None = None,
    precision: int = 6,
) -> None:
    """Registry writer: the (single, or ``group``) skeleton dataset as a BVH file, atomically."""
    from ..store import atomic_file

    candidates = {g: d for g, d in datasets.items() if "joint_rotation" in d.variables}
    if group is not None:
        key = "/" + group.strip("/")
        if key not in candidates:
            raise FormatError(
                f"{path}: no skeleton dataset {key!r}; have {', '.join(candidates) or 'none'}"
            )
        ds = candidates[key]
    elif len(candidates) == 1:
        ds = next(iter(candidates.values()))
    else:
        raise FormatError(
            f"{path}: BVH holds one skeleton; found {len(candidates)} datasets with joint_rotation "
            f"({', '.join(candidates) or 'none'}); choose one with group=..."
        )
    text = bvh_text(ds, units=units, precision=int(precision))
    with atomic_file(path, overwrite=overwrite) as tmp:
        tmp.write_text(text)


def _sniff(path: Path, head: bytes) -> bool:
    return head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"HIERARCHY")


FORMAT = register(
    FileFormat(
        name="bvh",
        description="BVH skeleton animation (bvhio, checked so it never hangs); writer included",
        extensions=(".bvh",),
        read=read_bvh,
        write=write_bvh,
        sniff=_sniff,
        priority=5,
        options=("units", "trial", "group", "precision"),
    )
)
