"""Bonn bidirectional image files (BDI, ``!BDIF06R2!``) <-> ``btf``, lazily.

Layout (little-endian): signature; meta-data and sampling blocks (see
:mod:`._bonn_io`); u32 width, u32 height; u32 scan lines per chunk; u8
compression (0 full uncompressed, 1 full bzip2 -- not supported, 2 sparse
uncompressed); width x height u8 mask, texel (y, x) at byte ``y * width + x``
(0 = ABRDF missing); u32 rotation count and that many 3 x 3 f32 matrices;
then the chunks. Stored ABRDFs are those with mask != 0 (all of them for
compression 0) in texel order (x fastest); each chunk holds ``width x scan
lines`` of them (the last may hold fewer, or be padded with zero ABRDFs up to
full scan lines, as the Bonn btflib writer does) and is a u32 byte count followed by
the ABRDFs, each ``nViews x nLights x nChannels`` halfs in C order (channel
fastest, then light, then view).

The reader checks the whole chunk table against the file size when it opens
the file, and returns a dask array that reads only the chunks a block of
texel rows needs. Missing ABRDFs of a sparse BDI are NaN (``fill`` option).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FormatError
from ._bonn_factors import _common_attrs, check_origin
from ._bonn_io import (
    BinaryReader,
    BonnHeader,
    header_from_dataset,
    meta_block_bytes,
    read_extent,
    read_meta_block,
    read_rotations,
    read_sampling_block,
    rotations_bytes,
    sampling_block_bytes,
)

if TYPE_CHECKING:
    import xarray as xr

SIGNATURE = "!BDIF06R2!"
HALF = np.dtype("<f2")


def _layout(r: BinaryReader) -> dict[str, Any]:
    h = BonnHeader(signature=SIGNATURE)
    read_meta_block(r, h)
    read_sampling_block(r, h)
    read_extent(r, h)
    lines = r.u32("scan lines per chunk")
    if lines == 0:
        raise r.fail("scan lines per chunk", "is 0")
    compression = r.u8("compression")
    if compression == 1:
        raise r.fail("compression", "is 1 (bzip2-compressed BDI), which is not supported")
    if compression not in (0, 2):
        raise r.fail("compression", f"is {compression}, expected 0 or 2")
    mask = r.array("u1", h.width * h.height, "mask").reshape(h.height, h.width) != 0
    if compression == 0:
        mask[:] = True
    read_rotations(r, h)
    abrdf = h.n_views * h.n_lights * h.n_channels
    per_chunk = h.width * lines
    stored = int(mask.sum())
    n_chunks = -(-stored // per_chunk)
    begin = r.pos
    need = n_chunks * 4 + stored * abrdf * HALF.itemsize
    if need > r.remaining:
        raise FormatError(
            f"{r.path}: field 'chunks' at byte {begin}: {stored} ABRDFs of {abrdf} halfs in "
            f"{n_chunks} chunks need {need} bytes but only {r.remaining} remain; the file is "
            "truncated"
        )
    offsets = np.empty(n_chunks, np.int64)
    pos = begin
    for c in range(n_chunks):
        count = min(per_chunk, stored - c * per_chunk)
        r.fh.seek(pos)
        size = r.u32(f"chunk {c} size")
        exact = count * abrdf * HALF.itemsize
        # the Bonn btflib writer pads the last chunk with zero ABRDFs to full scan lines
        padded = per_chunk * abrdf * HALF.itemsize if c == n_chunks - 1 else exact
        if size not in (exact, padded):
            also = f" or {padded} (padded to {per_chunk})" if padded != exact else ""
            raise FormatError(
                f"{r.path}: field 'chunk {c} size' at byte {pos}: is {size}, expected "
                f"{exact} ({count} ABRDFs of {abrdf} halfs){also}"
            )
        offsets[c] = pos + 4
        pos += 4 + size
    return {
        "header": h,
        "mask": mask,
        "per_chunk": per_chunk,
        "offsets": offsets,
        "abrdf": abrdf,
    }


def _read_rows(
    path: str, layout: dict[str, Any], y0: int, y1: int, fill: float, flip: bool
) -> np.ndarray:
    """Texel rows y0..y1 (file order) as (light, view, channel, y1-y0, width) float16."""
    h: BonnHeader = layout["header"]
    mask = layout["mask"]
    flat_mask = mask.reshape(-1)
    w = h.width
    before = int(np.count_nonzero(flat_mask[: y0 * w]))
    count = int(np.count_nonzero(flat_mask[y0 * w : y1 * w]))
    abrdf = layout["abrdf"]
    per_chunk = layout["per_chunk"]
    data = np.empty((count, abrdf), HALF)
    done = 0
    with open(path, "rb") as fh:
        while done < count:
            s = before + done
            chunk, within = divmod(s, per_chunk)
            n = min(count - done, per_chunk - within)
            fh.seek(int(layout["offsets"][chunk]) + within * abrdf * 2)
            raw = np.fromfile(fh, dtype=HALF, count=n * abrdf)
            if raw.size != n * abrdf:
                raise FormatError(f"{path}: chunk {chunk} ends early (the file changed?)")
            data[done : done + n] = raw.reshape(n, abrdf)
            done += n
    bad = int(np.count_nonzero(~np.isfinite(data)))
    if bad:
        raise FormatError(
            f"{path}: variable 'reflectance' rows {y0}..{y1 - 1}: {bad} halfs are NaN or Inf; "
            "the file is damaged"
        )
    texels = np.full(((y1 - y0) * w, abrdf), fill, dtype=np.float16)
    texels[flat_mask[y0 * w : y1 * w]] = data
    out = texels.reshape(y1 - y0, w, h.n_views, h.n_lights, h.n_channels).transpose(3, 2, 4, 0, 1)
    return np.ascontiguousarray(out[:, :, :, ::-1] if flip else out)


def read_bdi(r: BinaryReader, image_origin: str, fill: float = np.nan) -> xr.Dataset:
    """A BDI file (cursor after the signature) as a lazy ``btf`` dataset."""
    import dask
    import dask.array as da

    from ..schemas import btf

    check_origin(image_origin)
    layout = _layout(r)
    h: BonnHeader = layout["header"]
    row_bytes = h.width * layout["abrdf"] * 2
    step = max(1, min(h.height, (64 << 20) // max(1, row_bytes)))
    flip = image_origin == "bottom-left"
    blocks = []
    starts = list(range(0, h.height, step))
    for y0 in starts:
        y1 = min(h.height, y0 + step)
        shape = (h.n_lights, h.n_views, h.n_channels, y1 - y0, h.width)
        task = dask.delayed(_read_rows, pure=True)(str(r.path), layout, y0, y1, fill, flip)
        blocks.append(da.from_delayed(task, shape, np.float16))
    if flip:
        blocks = blocks[::-1]
    refl = da.concatenate(blocks, axis=3)
    attrs = _common_attrs(h, r.path, image_origin)
    attrs["bonn_scan_lines_per_chunk"] = int(layout["per_chunk"] // h.width)
    if not layout["mask"].all():
        attrs["bonn_missing_abrdfs"] = int((~layout["mask"]).sum())
    return btf.from_numpy(
        refl,
        h.light_theta,
        h.light_phi,
        h.view_theta,
        h.view_phi,
        channel=h.channel_names,
        color_space="spectral" if h.n_channels > 3 else "linear_rgb",
        **attrs,
    )


def write_bdi(fh: Any, ds: Any, path: Path, *, scan_lines: int = 4) -> None:
    """Write a ``btf`` dataset as a dense BDI (compression 2, full mask), streaming rows."""
    if ds.attrs.get("color_space") not in ("linear_rgb", "spectral"):
        raise FormatError(
            f"{path}: BDI files store linear values; this dataset is in "
            f"{ds.attrs.get('color_space')!r} (decode it first)"
        )
    origin = check_origin(str(ds.attrs.get("image_origin", "top-left")))
    h = header_from_dataset(ds, SIGNATURE)
    h.rotations = h.rotations.reshape(-1, 3, 3)
    fh.write(SIGNATURE.encode("ascii") + meta_block_bytes(h) + sampling_block_bytes(h))
    fh.write(struct.pack("<IIIB", h.width, h.height, scan_lines, 2))
    fh.write(np.ones(h.width * h.height, np.uint8).tobytes())
    fh.write(rotations_bytes(h))
    refl = ds["reflectance"].variable
    for y0 in range(0, h.height, scan_lines):
        y1 = min(h.height, y0 + scan_lines)
        if origin == "bottom-left":
            block = np.asarray(refl[:, :, :, h.height - y1 : h.height - y0, :])[:, :, :, ::-1]
        else:
            block = np.asarray(refl[:, :, :, y0:y1, :])
        abrdfs = block.transpose(3, 4, 1, 0, 2).astype(HALF)  # (y, x, view, light, channel)
        if not np.all(np.isfinite(abrdfs)):
            raise FormatError(
                f"{path}: reflectance rows {y0}..{y1 - 1} hold NaN/Inf or values beyond the "
                "half-float range (65504); BDI stores finite halfs"
            )
        fh.write(struct.pack("<I", abrdfs.nbytes))
        fh.write(np.ascontiguousarray(abrdfs).tobytes())
