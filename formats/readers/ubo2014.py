"""Bonn University BTF files (UBO2014 and btflib): DFMF, FMF, PVF and BDI.

Reading: ``!DFMF08FCR`` (per-channel factorisation after a colour
decorrelation; the UBO2014 ``.btf`` files), ``!FMF12FCER`` and
``!FMF06FC[R]`` (one factorisation for all channels), ``!PVF06FC[R]``
(per-view factorisations with means) become ``btf_factors`` datasets without
decompressing; ``!BDIF06R2!`` (uncompressed ABRDF chunks) becomes a lazy
``btf``. Writing: ``btf_factors`` as DFMF (one channel per group) or FMF (one
group), ``btf`` as a dense BDI.

Conventions (explicit, so nothing is silently guessed):

- Bonn rows are ``view * nLights + light`` (times channels for FMF); the
  datasets use the schemas' (light, view, channel) order; the permutation is
  exact, in both directions. ``nLights != nViews`` is fine.
- Columns are ``y * width + x`` where ``y`` counts the file's scan lines.
  ``image_origin="top-left"`` (default) keeps that order (texel row 0 is the
  file's first scan line, shown at the top, as btflib displays it);
  ``"bottom-left"`` reverses the rows so that y grows upwards (OpenGL texture
  convention). The dataset records the choice in ``image_origin`` and the
  writers undo it, so files round-trip either way.
- Values are never clamped: HDR values above 1 (and the log-coded channels
  of the colour models) are kept as stored.
- Directions are (theta, phi) in radians as stored (float32 in the file).
- Every length a header claims is checked against the file size before
  anything is allocated; damaged files raise :class:`FormatError` naming the
  file, the field and its byte offset.

Examples
--------
>>> from cgstore.formats import registry
>>> registry.get("ubo2014").extensions
('.btf', '.bdi', '.ubo')
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError
from ..registry import FileFormat, register
from ._bonn_bdi import SIGNATURE as BDI_SIGNATURE
from ._bonn_bdi import read_bdi, write_bdi
from ._bonn_factors import check_origin, read_dfmf, read_fmf, read_pvf, write_dfmf, write_fmf
from ._bonn_io import BinaryReader

#: Signatures, longest first (``!FMF06FCR`` must win over ``!FMF06FC``).
SIGNATURES: dict[str, str] = {
    "!DFMF08FCR": "dfmf",
    "!FMF12FCER": "fmf",
    "!FMF06FCR": "fmf",
    "!FMF06FC": "fmf",
    "!PVF06FCR": "pvf",
    "!PVF06FC": "pvf",
    BDI_SIGNATURE: "bdi",
}
_BY_LENGTH = sorted(SIGNATURES, key=len, reverse=True)


def identify(head: bytes) -> str | None:
    """The Bonn signature ``head`` starts with (longest match), or ``None``."""
    for sig in _BY_LENGTH:
        if head.startswith(sig.encode("ascii")):
            return sig
    return None


def read_ubo2014(
    path: Path,
    *,
    image_origin: str = "top-left",
    group: str | None = None,
    fill: float = float("nan"),
    **_: Any,
) -> dict[str, Any]:
    """Read a Bonn BTF file into ``{group: dataset}``.

    Parameters
    ----------
    path
        The file.
    image_origin
        ``"top-left"`` (default) or ``"bottom-left"``; see the module notes.
    group
        Group name; default ``btf/<file stem>``.
    fill
        Value of the missing ABRDFs of a sparse BDI (default NaN).

    Returns
    -------
    dict
        One ``btf_factors`` (DFMF, FMF, PVF) or ``btf`` (BDI) dataset.
    """
    path = Path(path)
    check_origin(image_origin)
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({exc.strerror})") from None
    with fh:
        r = BinaryReader(fh, path)
        head = fh.read(16)
        sig = identify(head)
        if sig is None:
            known = ", ".join(SIGNATURES)
            raise FormatError(
                f"{path}: field 'signature': unknown Bonn BTF signature {head[:10]!r}; "
                f"known signatures: {known}"
            )
        fh.seek(len(sig))
        kind = SIGNATURES[sig]
        if kind == "dfmf":
            ds = read_dfmf(r, sig, image_origin)
        elif kind == "fmf":
            ds = read_fmf(r, sig, image_origin)
        elif kind == "pvf":
            ds = read_pvf(r, sig, image_origin)
        else:
            ds = read_bdi(r, image_origin, float(fill))
    return {group or f"btf/{path.stem}": ds}


def write_ubo2014(
    path: Path,
    datasets: Mapping[str, Any],
    *,
    overwrite: bool = False,
    layout: str | None = None,
    scalar_size: int = 2,
    **_: Any,
) -> None:
    """Write one BTF dataset as a Bonn file, atomically.

    Parameters
    ----------
    path
        Target file.
    datasets
        Exactly one ``btf_factors`` or ``btf`` dataset.
    overwrite
        Replace an existing file.
    layout
        ``"dfmf"``, ``"fmf"`` or ``"bdi"``; default: DFMF for per-channel
        factors, FMF for one-group factors, BDI for a ``btf``.
    scalar_size
        Bytes per stored factor value: 2 (half, what Bonn tools write), 4 or 8.
    """
    from ..store import atomic_file

    if len(datasets) != 1:
        raise FormatError(
            f"{path}: a Bonn BTF file holds one BTF; got {len(datasets)} datasets "
            f"({', '.join(datasets)}); convert one group at a time"
        )
    ((_, ds),) = datasets.items()
    kind = ds.attrs.get("cgstore_kind")
    if layout is None:
        if kind == "btf":
            layout = "bdi"
        elif kind == "btf_factors":
            layout = (
                "dfmf" if int(np.ravel(ds.attrs.get("channels_per_group", 1))[0]) == 1 else "fmf"
            )
        else:
            raise FormatError(f"{path}: cannot write a {kind!r} dataset as a Bonn BTF file")
    if layout not in ("dfmf", "fmf", "bdi"):
        raise FormatError(f"layout must be dfmf, fmf or bdi, got {layout!r}")
    with atomic_file(path, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
        if layout == "dfmf":
            write_dfmf(fh, ds, Path(path), scalar_size=int(scalar_size))
        elif layout == "fmf":
            write_fmf(fh, ds, Path(path), scalar_size=int(scalar_size))
        else:
            if kind != "btf":
                raise FormatError(f"{path}: BDI holds an uncompressed 'btf', got {kind!r}")
            write_bdi(fh, ds, Path(path))


def _sniff(path: Path, head: bytes) -> bool:
    return identify(head) is not None


FORMAT = register(
    FileFormat(
        name="ubo2014",
        description="Bonn BTF (UBO2014 DFMF .btf, FMF, PVF, BDI)",
        extensions=(".btf", ".bdi", ".ubo"),
        magic=tuple(sig.encode("ascii") for sig in _BY_LENGTH),
        read=read_ubo2014,
        write=write_ubo2014,
        sniff=_sniff,
        priority=5,
        options=("image_origin", "group", "fill", "layout", "scalar_size"),
    )
)
