"""Named body points of a trial, for any marker set: C3D markers or BVH joints, per subject.

Marker names differ between labs (Plug-in Gait ``LFHD``, Qualisys ``L_HDF``,
BTS ``r heel``) and a file may hold several subjects or objects, each label
prefixed by its name (``Daphnee:ASISr``, ``boite:avant_droit``). Here labels
are matched by a *normalised* name: the subject prefix (text up to the last
``:``) removed, lower case, spaces, ``_`` and ``-`` removed. Presets list
normalised names; a preset matches a subject when that subject has every
name it needs.

A :class:`Points` object gives one subject's trajectories on one clock:
``time_mocap`` for markers (``marker_position``), ``time_bvh`` for a BVH
skeleton (world joint positions from forward kinematics). Lengths in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from cgstore.formats.errors import ParameterError, SchemaError

#: Head-marker presets: (front, back) pairs, normalised names.
HEAD_PRESETS: dict[str, tuple[tuple[str, str], ...]] = {
    "plug-in-gait": (("lfhd", "lbhd"), ("rfhd", "rbhd")),
    "qualisys": (("lhdf", "lhdb"), ("rhdf", "rhdb")),
}
#: BVH joints taken as the head (normalised).
HEAD_JOINTS = ("head",)
_HEEL = ("hee", "heel", "fcc", "cal", "calc", "he")
_TOE = ("toe", "met", "mt2", "fm2", "mh2", "toebase", "toes", "fm1", "mt1")
_PELVIS_SIDED = ("asi", "asis", "psi", "psis", "ias", "ips")
_PELVIS = ("sacr", "sacrum", "sacral", "sac", "hips", "hip", "pelvis")
_FOOT_JOINTS = ("foot", "ankle")
_TOE_JOINTS = ("toebase", "toe", "toes")
_SIDE_WORDS = {"left": ("l", "left"), "right": ("r", "right")}


def normalise(label: str) -> str:
    """``"Daphnee:L_HDF "`` -> ``"lhdf"``: subject prefix, case, spaces, ``_`` and ``-`` dropped."""
    name = str(label).rsplit(":", 1)[-1]
    return "".join(c for c in name.lower() if c not in " _-\t")


def subject_of(label: str) -> str:
    """The subject prefix of a label (``"Daphnee:ASISr"`` -> ``"Daphnee"``; none: ``""``)."""
    label = str(label)
    return label.rsplit(":", 1)[0].strip() if ":" in label else ""


def sided(side: str, bases: Sequence[str]) -> list[str]:
    """Normalised names of a sided landmark: ``l`` + base, base + ``l``, ``left`` + base ..."""
    out = []
    for word in _SIDE_WORDS[side]:
        for b in bases:
            out += [word + b, b + word]
    return out


@dataclass
class Points:
    """Trajectories of one subject's points on one clock."""

    clock: str  # "time_mocap" or "time_bvh"
    labels: list[str]  # full labels as in the file
    positions: np.ndarray  # (time, point, 3) metres, NaN where missing
    subject: str
    kind: str  # "marker" or "joint"
    rate_hz: float  # nominal frame rate of the clock

    def find(self, candidates: Sequence[str]) -> str | None:
        """The first label whose normalised name is among ``candidates`` (in their order)."""
        norm = {normalise(lab): lab for lab in reversed(self.labels)}
        for c in candidates:
            if normalise(c) in norm:
                return norm[normalise(c)]
        return None

    def track(self, label: str) -> np.ndarray:
        """``(time, 3)`` trajectory of ``label`` (a full label, or a name matched normalised)."""
        if label not in self.labels:
            found = self.find([label])
            if found is None:
                shown = ", ".join(self.labels[:40]) + (" ..." if len(self.labels) > 40 else "")
                who = f" of subject {self.subject!r}" if self.subject else ""
                raise ParameterError(f"no {self.kind} {label!r}{who}; {self.kind}s: {shown}")
            label = found
        return np.asarray(self.positions[:, self.labels.index(label)], dtype=np.float64)

    def times(self, ds: Any) -> np.ndarray:
        return np.asarray(ds[self.clock].values, dtype=np.float64)


def subjects(labels: Sequence[str]) -> dict[str, list[str]]:
    """Labels grouped by subject prefix, in file order (``""``: labels without a prefix)."""
    out: dict[str, list[str]] = {}
    for lab in labels:
        out.setdefault(subject_of(lab), []).append(str(lab))
    return out


def _subject_score(labels: Sequence[str]) -> int:
    """How many head, foot and pelvis landmarks a subject's labels hold (to pick the walker)."""
    names = {normalise(lab) for lab in labels}
    wanted = [n for pairs in HEAD_PRESETS.values() for p in pairs for n in p]
    for side in ("left", "right"):
        wanted += sided(side, _HEEL + _TOE + _PELVIS_SIDED)
    wanted += list(_PELVIS)
    return sum(n in names for n in set(wanted))


def points(ds: Any, subject: str | None = None) -> Points:
    """One subject's points: markers when the trial has them, else BVH joints.

    Parameters
    ----------
    subject
        Label prefix (``"Daphnee"`` for ``Daphnee:ASISr``); ``None``: the
        subject holding the most head/foot/pelvis landmarks (labels without
        prefix form the subject ``""``).
    """
    if "marker_position" in ds and ds.sizes.get("marker", 0) > 0:
        labels = [str(m) for m in ds["marker"].values]
        groups = subjects(labels)
        if subject is None:
            subject = max(groups, key=lambda s: (_subject_score(groups[s]), len(groups[s])))
        elif subject not in groups:
            raise ParameterError(
                f"trial {ds.attrs.get('trial', '?')!r}: no subject {subject!r}; subjects "
                f"(label prefixes): {', '.join(repr(s) for s in groups)}"
            )
        idx = [labels.index(lab) for lab in groups[subject]]
        pos = np.asarray(ds["marker_position"].values, dtype=np.float64)[:, idx]
        return Points(
            "time_mocap", groups[subject], pos, subject, "marker", _rate(ds, "time_mocap")
        )
    if "joint_rotation" in ds:
        from .skeleton import forward_kinematics

        world, _ = forward_kinematics(ds)
        names = [str(n) for n in ds["joint"].values]
        return Points("time_bvh", names, world, "", "joint", _rate(ds, "time_bvh"))
    raise SchemaError(
        f"trial {ds.attrs.get('trial', '?')!r} has neither markers (marker_position) "
        "nor a skeleton (joint_rotation)"
    )


def _rate(ds: Any, clock: str) -> float:
    t = np.asarray(ds[clock].values, dtype=np.float64)
    rate = ds[clock].attrs.get("rate_hz")
    if rate is None or not float(rate) > 0:
        rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1.0
    return float(rate)


def head_pairs(pts: Points) -> tuple[str, list[tuple[str, str]]]:
    """The first head preset whose (front, back) pairs the subject has: ``(preset, pairs)``.

    Pairs are full labels; a preset matches with at least one complete pair.
    Raises :class:`SchemaError` naming the presets when none matches.
    """
    for name, pairs in HEAD_PRESETS.items():
        found = [(pts.find([f]), pts.find([b])) for f, b in pairs]
        usable = [(f, b) for f, b in found if f is not None and b is not None]
        if usable:
            return name, usable
    shown = "; ".join(
        f"{n}: {' '.join(x.upper() for p in pairs for x in p)}" for n, pairs in HEAD_PRESETS.items()
    )
    raise SchemaError(
        f"no head markers of a known set ({shown}) in {pts.kind}s "
        f"{', '.join(pts.labels[:30])}{' ...' if len(pts.labels) > 30 else ''}; name them with "
        "--head-markers FRONT/BACK,... (pairs) or three or more markers (rigid-body fit)"
    )


def parse_head_markers(text: str | Sequence[str]) -> tuple[list[tuple[str, str]], list[str]]:
    """``"LFHD/LBHD,RFHD/RBHD"`` -> pairs; ``"H1,H2,H3"`` -> rigid-body markers (>= 3).

    Returns ``(pairs, cluster)``: one of them is empty.
    """
    items = [t.strip() for t in (text.split(",") if isinstance(text, str) else text) if t.strip()]
    if items and all("/" in t for t in items):
        pairs = []
        for t in items:
            f, b = (s.strip() for s in t.split("/", 1))
            if not f or not b:
                raise ParameterError(f"head markers {t!r}: expected FRONT/BACK")
            pairs.append((f, b))
        return pairs, []
    if any("/" in t for t in items) or len(items) < 3:
        raise ParameterError(
            f"head markers {text!r}: expected FRONT/BACK pairs (LFHD/LBHD,RFHD/RBHD) or "
            "three or more marker names for a rigid-body fit"
        )
    return [], items


def foot_landmarks(
    pts: Points, names: Sequence[str] | None = None
) -> tuple[dict[str, str], dict[str, str], list[str]]:
    """Heel, toe (per foot) and pelvis labels of a subject: ``(heels, toes, pelvis)``.

    ``names``: ``(LEFT_HEEL, RIGHT_HEEL)`` or ``(LEFT_HEEL, RIGHT_HEEL, LEFT_TOE,
    RIGHT_TOE)`` given by the user; otherwise found by name (markers: heel
    ``HEE``/``heel``/``FCC``, toe ``TOE``/``met``/``FM2``; joints:
    ``LeftFoot``/``RightFoot``, ``LeftToeBase``). Toes may be missing.
    """
    heels: dict[str, str] = {}
    toes: dict[str, str] = {}
    sides = ("left", "right")
    if names:
        names = list(names)
        if len(names) not in (2, 4):
            raise ParameterError(
                f"foot markers {names}: expected LEFT_HEEL,RIGHT_HEEL[,LEFT_TOE,RIGHT_TOE]"
            )
        for k, side in enumerate(sides):
            heels[side] = pts.find([names[k]]) or _missing(pts, names[k])
            if len(names) == 4:
                toes[side] = pts.find([names[2 + k]]) or _missing(pts, names[2 + k])
    else:
        heel_bases = _HEEL if pts.kind == "marker" else _FOOT_JOINTS
        toe_bases = _TOE if pts.kind == "marker" else _TOE_JOINTS
        for side in sides:
            h = pts.find(sided(side, heel_bases))
            if h is not None:
                heels[side] = h
            t = pts.find(sided(side, toe_bases))
            if t is not None:
                toes[side] = t
        if len(heels) < 2:
            raise SchemaError(
                f"no heel {pts.kind}s for both feet among {', '.join(pts.labels[:30])}"
                f"{' ...' if len(pts.labels) > 30 else ''}; name them with "
                "--foot-markers LEFT_HEEL,RIGHT_HEEL"
            )
    pelvis = [lab for lab in pts.labels if normalise(lab) in _pelvis_names()]
    return heels, toes, pelvis


def _pelvis_names() -> set[str]:
    return set(_PELVIS) | set(sided("left", _PELVIS_SIDED)) | set(sided("right", _PELVIS_SIDED))


def _missing(pts: Points, name: str) -> str:
    raise ParameterError(
        f"no {pts.kind} {name!r}"
        + (f" of subject {pts.subject!r}" if pts.subject else "")
        + f"; {pts.kind}s: {', '.join(pts.labels[:40])}"
    )


def vertical_axis(pts: Points) -> int:
    """Index of the vertical axis: along which head points sit farthest from the feet.

    Falls back to the axis of largest spread of all points (BVH: usually Y, 1).
    """
    top = [lab for lab in pts.labels if normalise(lab) in _head_names()]
    try:
        heels, toes, _ = foot_landmarks(pts)
        bottom = list(heels.values()) + list(toes.values())
    except SchemaError:
        bottom = []
    with np.errstate(all="ignore"):
        if top and bottom:
            hi = np.nanmean(np.stack([pts.track(m) for m in top]), axis=(0, 1))
            lo = np.nanmean(np.stack([pts.track(m) for m in bottom]), axis=(0, 1))
            if np.all(np.isfinite(hi - lo)):
                return int(np.argmax(np.abs(hi - lo)))
        frame = np.nanmedian(pts.positions, axis=0)
        spread = np.nanmax(frame, axis=0) - np.nanmin(frame, axis=0)
    return int(np.nanargmax(spread)) if np.any(np.isfinite(spread)) else 2


def _head_names() -> set[str]:
    return {n for pairs in HEAD_PRESETS.values() for p in pairs for n in p} | set(HEAD_JOINTS)
