"""The factorised Bonn BTF formats (DFMF, FMF, PVF) <-> ``btf_factors``.

Layouts after the common header (see :mod:`._bonn_io`), all little-endian:

DFMF (``!DFMF08FCR``, UBO2014): u32 maximum component count, i32 colour
model id, 3 f32 colour mean, 3 x 3 f32 colour matrix (row-major); then per
channel: u8 scalar size (2 = half, 4, 8), u32 k, u32 rows, u32 cols, S (k),
U (rows x k, row-major), S*V (cols x k, row-major). Row = view * nLights +
light, column = y * width + x.

FMF (``!FMF12FCER``; ``!FMF06FC[R]`` lack the version byte): [u8 header
version; >= 1: u32 dynamic-range reduction (0 none, else log(x + 1e-5));
>= 2: u32 width, u32 height and that many halfs of a height map]; u32 component
count; u8 scalar size, u32 k, rows, cols, S, U, S*V as in DFMF, one
factorisation for all channels: row = (view * nLights + light) * nChannels +
channel.

PVF (``!PVF06FC[R]``): u32 component count, u32 view slots; per view: u8
scalar size, u32 k, u32 weights (texels), u32 dimension (nChannels x nLights),
eigenvalues (k), mean (dimension), components (dimension x k), weights
(texels x k). The legacy variant has no meta block: i32 magic 301074, u32
components, u32 width, u32 height, u32 view slots, then the sampling block.

The factors become a ``btf_factors`` dataset without decompressing: rows are
permuted from Bonn's (view, light, channel) to the schema's (light, view,
channel) order, ``V = (S*V) / S`` (a component whose stored S is 0 uses the
norm of its S*V column instead) and ``V`` is reshaped to (component, y, x).
A PVF becomes one factorisation whose components are the views' components
side by side (U is block-structured and built lazily, per light).

Memory: S and U are read (they are small: rows x k); S*V, the large part, is
checked in one pass of 16 MiB blocks (size, NaN/Inf, column norms) and ``V``
is a dask array that reads it again, a block of texel rows at a time, when
it is computed or written to a store.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..color_models import (
    BONN_EPS,
    ColorModel,
    bonn_color_model,
    color_model_from_config,
    get_color_model,
)
from ..errors import FormatError, where
from ._bonn_io import (
    SCALAR_DTYPES,
    BinaryReader,
    BonnHeader,
    common_header_bytes,
    header_from_dataset,
    read_common_header,
    read_extent,
    read_sampling_block,
    to_half_checked,
)

if TYPE_CHECKING:
    import dask.array as da
    import xarray as xr

IMAGE_ORIGINS = ("top-left", "bottom-left")
PVF_LEGACY_MAGIC = 301074


def check_origin(image_origin: str) -> str:
    """Validate the ``image_origin`` option."""
    if image_origin not in IMAGE_ORIGINS:
        raise FormatError(
            f"image_origin must be one of {', '.join(IMAGE_ORIGINS)}, got {image_origin!r}"
        )
    return image_origin


def sampling_name(h: BonnHeader) -> str:
    """``'Dome I (151)'`` for 151 x 151 files, else a description of the grid."""
    if h.n_views == h.n_lights == 151:
        return "Dome I (151)"
    return f"Bonn ({h.n_views} views x {h.n_lights} lights)"


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class StoredSV:
    """Where a checked ``S*V`` matrix (cols x k, row-major) lies in the file.

    The reader checks every value for NaN/Inf and sums the column norms in
    one bounded-memory pass; the values themselves are read again, block by
    block, only when the dataset's ``V`` is computed.
    """

    path: str
    offset: int
    dtype: np.dtype
    cols: int
    k: int
    col_norms: np.ndarray

    def read(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Rows ``start:stop`` of S*V as (n, k) in the file's dtype."""
        stop = self.cols if stop is None else stop
        n = (stop - start) * self.k
        with open(self.path, "rb") as fh:
            fh.seek(self.offset + start * self.k * self.dtype.itemsize)
            raw = np.fromfile(fh, dtype=self.dtype, count=n)
        if raw.size != n:
            raise FormatError(f"{self.path}: S*V ends early; the file changed after it was read")
        return raw.reshape(stop - start, self.k)


_CHECK_BYTES = 16 << 20


def _read_svd(r: BinaryReader, label: str) -> tuple[np.ndarray, np.ndarray, StoredSV]:
    """One (S, U, S*V) record: u8 scalar size, u32 k, rows, cols, then the arrays.

    S and U are read; S*V is checked (size, NaN/Inf, column norms) in blocks of
    at most 16 MiB and returned as a :class:`StoredSV`.
    """
    size = r.u8(f"{label} scalar size")
    if size not in SCALAR_DTYPES:
        raise r.fail(f"{label} scalar size", f"is {size}, expected 2 (half), 4 or 8")
    dtype = SCALAR_DTYPES[size]
    k = r.u32(f"{label} component count")
    rows = r.u32(f"{label} rows")
    cols = r.u32(f"{label} columns")
    if k == 0:
        raise r.fail(f"{label} component count", "is 0")
    if k > rows or k > cols:
        raise r.fail(
            f"{label} component count",
            f"k = {k} exceeds min(rows, columns) = min({rows}, {cols}); an SVD has at most "
            "that many components",
        )
    s = r.array(dtype, k, f"{label} S")
    u = r.array(dtype, rows * k, f"{label} U").reshape(rows, k)
    for name, arr in (("S", s), ("U", u)):
        _check_finite(r, label, name, int(np.count_nonzero(~np.isfinite(arr))), arr.size)
    r.need(cols * k * size, f"{label} S*V")
    offset = r.pos
    norms2 = np.zeros(k, np.float64)
    bad = 0
    step = max(1, _CHECK_BYTES // (k * size))
    for start in range(0, cols, step):
        block = r.array(dtype, min(step, cols - start) * k, f"{label} S*V").reshape(-1, k)
        bad += int(np.count_nonzero(~np.isfinite(block)))
        if not bad:
            norms2 += np.einsum("ij,ij->j", block.astype(np.float64), block.astype(np.float64))
    _check_finite(r, label, "S*V", bad, cols * k)
    return s, u, StoredSV(str(r.path), offset, dtype, cols, k, np.sqrt(norms2))


def _check_finite(r: BinaryReader, label: str, name: str, bad: int, total: int) -> None:
    if bad:
        raise FormatError(
            f"{r.path}: {label} variable {name!r}: {bad} of {total} values are NaN or Inf; "
            "the file is damaged"
        )


def _effective_s(s: np.ndarray, col_norms: np.ndarray) -> np.ndarray:
    """S as float64; a stored 0 is replaced by the norm of its S*V column."""
    s64 = s.astype(np.float64)
    return np.where(s64 == 0, col_norms, s64)


def _split_sv(s: np.ndarray, sv: np.ndarray, out_dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """In-memory ``S*V`` (cols, k) -> (S (k,), V (k, cols)) with unit rows where S is the norm."""
    sv64 = sv.astype(np.float64)
    s64 = _effective_s(s, np.linalg.norm(sv64, axis=0))
    safe = np.where(s64 == 0, 1.0, s64)
    return s64, (sv64 / safe).T.astype(out_dtype)


def _v_rows(
    sv: StoredSV, s64: np.ndarray, y0: int, y1: int, width: int, dtype: np.dtype, flip: bool
) -> np.ndarray:
    """Texel rows y0..y1 (file order) of V = (S*V) / S as (k, y1 - y0, width)."""
    safe = np.where(s64 == 0, 1.0, s64)
    block = sv.read(y0 * width, y1 * width).astype(np.float64) / safe
    v = block.T.reshape(sv.k, y1 - y0, width).astype(dtype)
    return np.ascontiguousarray(v[:, ::-1]) if flip else v


def _lazy_v(
    sv: StoredSV, s64: np.ndarray, h: BonnHeader, image_origin: str, dtype: np.dtype
) -> da.Array:
    """V (k, y, x) as a dask array that reads S*V from the file one block of rows at a time."""
    import dask
    import dask.array as da

    flip = image_origin == "bottom-left"
    step = max(1, min(h.height, (32 << 20) // max(1, h.width * sv.k * 8)))
    blocks = []
    for y0 in range(0, h.height, step):
        y1 = min(h.height, y0 + step)
        task = dask.delayed(_v_rows, pure=True)(sv, s64, y0, y1, h.width, dtype, flip)
        blocks.append(da.from_delayed(task, (sv.k, y1 - y0, h.width), dtype))
    if flip:
        blocks = blocks[::-1]
    return da.concatenate(blocks, axis=1)


def _float_dtype(*arrays: np.ndarray) -> np.dtype:
    return np.result_type(*[a.dtype for a in arrays]).newbyteorder("=")


def _spatial(v: np.ndarray, h: BonnHeader, image_origin: str) -> np.ndarray:
    """(k, height*width) -> (k, y, x), flipped for a bottom-left origin."""
    img = v.reshape(v.shape[0], h.height, h.width)
    return img[:, ::-1, :] if image_origin == "bottom-left" else img


def _pad_components(v: Any, k_max: int) -> np.ndarray | da.Array:
    """(k, y, x) -> (k_max, y, x) with zero components (lazy when ``v`` is a dask array)."""
    import dask.array as da

    k = v.shape[0]
    if k == k_max:
        return v
    zeros = da.zeros((k_max - k, *v.shape[1:]), dtype=v.dtype, chunks=v.shape)
    return da.concatenate([da.asarray(v), zeros], axis=0)


def _stack(groups: list[Any]) -> np.ndarray | da.Array:
    import dask.array as da

    if all(isinstance(g, np.ndarray) for g in groups):
        return np.stack(groups)
    return da.stack([da.asarray(g) for g in groups])


def _common_attrs(h: BonnHeader, path: Path, image_origin: str) -> dict[str, Any]:
    return {
        "sampling": sampling_name(h),
        "source_file": str(path),
        "reader": "ubo2014",
        "image_origin": image_origin,
        **h.attrs(),
    }


def _dataset(
    h: BonnHeader,
    U: Any,
    S: np.ndarray,
    V: Any,
    rank: np.ndarray,
    model: Any,
    attrs: dict[str, Any],
    mean: Any = None,
) -> xr.Dataset:
    from ..schemas import btf_factors

    color_space = model.color_space
    if h.n_channels > 3 and model.name in ("rgb", "rgb_log"):
        color_space = "spectral"
    return btf_factors.from_numpy(
        U,
        S,
        V,
        h.light_theta,
        h.light_phi,
        h.view_theta,
        h.view_phi,
        channel=h.channel_names,
        rank=rank,
        mean=mean,
        color_space=color_space,
        color_model=model.config(),
        **attrs,
    )


def read_dfmf(r: BinaryReader, signature: str, image_origin: str) -> xr.Dataset:
    """A DFMF file (cursor after the signature) as a ``btf_factors`` dataset."""
    h = read_common_header(r, signature)
    n_max = r.u32("maximum component count")
    code = r.i32("colour model")
    color_mean = r.array("<f4", 3, "colour mean")
    color_matrix = r.array("<f4", 9, "colour transformation matrix").reshape(3, 3)
    try:
        model = bonn_color_model(code, {"mean": color_mean, "matrix": color_matrix})
    except FormatError as exc:
        raise FormatError(f"{r.path}: field 'colour model': {exc}") from None
    if model.channels is not None and model.channels != h.n_channels:
        raise FormatError(
            f"{r.path}: field 'colour model': model {code} ({model.name}) needs 3 channels, "
            f"the file has {h.n_channels}"
        )
    n_rows = h.n_lights * h.n_views
    n_cols = h.width * h.height
    records = []
    for c, name in enumerate(h.channel_names):
        label = f"channel {c} ({name})"
        s, u, sv = _read_svd(r, label)
        rows, cols = u.shape[0], sv.cols
        if rows == n_rows and cols == n_cols:
            record: tuple[Any, ...] = (s, u, sv)
        elif rows == n_cols and cols == n_rows:  # images stacked column-wise: B^T = U (S V)^T
            s32 = s.astype(np.float32)
            svm = sv.read()
            record = (s32, svm / np.where(s32 == 0, 1, s32), u * s32)
        else:
            raise FormatError(
                f"{r.path}: {label}: the factor matrices are {rows} x {cols}, expected "
                f"lights x views = {n_rows} rows and width x height = {n_cols} columns"
            )
        if s.size > n_max:
            raise FormatError(
                f"{r.path}: {label} component count: {s.size} exceeds the header's maximum {n_max}"
            )
        records.append(record)
    k_max = max(rec[0].size for rec in records)
    u_dtype = _float_dtype(*[rec[1] for rec in records])
    v_dtype = np.dtype(np.float64) if u_dtype == np.float64 else np.dtype(np.float32)
    n_c = h.n_channels
    U = np.zeros((n_c, n_rows, k_max), u_dtype)
    S = np.zeros((n_c, k_max), v_dtype)
    V_groups = []
    rank = np.zeros(n_c, np.int32)
    for c, (s, u, sv) in enumerate(records):
        k = s.size
        # Bonn row v * nL + l  ->  schema row l * nV + v
        U[c, :, :k] = u.reshape(h.n_views, h.n_lights, k).transpose(1, 0, 2).reshape(n_rows, k)
        if isinstance(sv, StoredSV):
            s64 = _effective_s(s, sv.col_norms)
            v = _lazy_v(sv, s64, h, image_origin, v_dtype)
        else:
            s64, vm = _split_sv(s, sv, v_dtype)
            v = _spatial(vm, h, image_origin)
        S[c, :k] = s64
        V_groups.append(_pad_components(v, k_max))
        rank[c] = k
    V = _stack(V_groups)
    attrs = _common_attrs(h, r.path, image_origin)
    attrs["bonn_color_model"] = int(code)
    attrs["bonn_color_mean"] = [float(v) for v in color_mean]
    attrs["bonn_color_matrix"] = json.dumps(color_matrix.astype(np.float64).tolist())
    return _dataset(h, U, S, V, rank, model, attrs)


def read_fmf(r: BinaryReader, signature: str, image_origin: str) -> xr.Dataset:
    """An FMF file as a one-group ``btf_factors`` dataset."""
    h = read_common_header(r, signature)
    header_version = 0
    drr = 0
    if signature == "!FMF12FCER":
        header_version = r.u8("FMF header version")
        if header_version > 2:
            raise r.fail("FMF header version", f"is {header_version}, expected 0, 1 or 2")
    if header_version >= 1:
        drr = r.u32("dynamic range reduction")
    if header_version >= 2:
        hm_w = r.u32("height map width")
        hm_h = r.u32("height map height")
        r.skip(2 * hm_w * hm_h, "height map")
    n_max = r.u32("component count")
    s, u, sv = _read_svd(r, "FMF")
    n_rows = h.n_lights * h.n_views * h.n_channels
    n_cols = h.width * h.height
    if (u.shape[0], sv.cols) != (n_rows, n_cols):
        raise FormatError(
            f"{r.path}: FMF: the factor matrices are {u.shape[0]} x {sv.cols}, expected "
            f"lights x views x channels = {n_rows} rows and width x height = {n_cols} columns "
            "(the transposed, images-stacked FMF layout is not supported)"
        )
    if s.size > n_max:
        raise FormatError(
            f"{r.path}: FMF component count: {s.size} exceeds the header's maximum {n_max}"
        )
    k = s.size
    v_dtype = np.dtype(np.float64) if u.dtype == np.float64 else np.dtype(np.float32)
    rows = u.reshape(h.n_views, h.n_lights, h.n_channels, k).transpose(1, 0, 2, 3)
    U = rows.reshape(1, n_rows, k).astype(u.dtype.newbyteorder("="))
    s64 = _effective_s(s, sv.col_norms)
    V = _lazy_v(sv, s64, h, image_origin, v_dtype)[None]
    model = get_color_model("rgb_log", eps=BONN_EPS) if drr else get_color_model("rgb")
    attrs = _common_attrs(h, r.path, image_origin)
    attrs["bonn_fmf_header_version"] = int(header_version)
    return _dataset(h, U, s64[None], V, np.array([k], np.int32), model, attrs)


def _pvf_u_block(cs: np.ndarray, l0: int, l1: int) -> np.ndarray:
    """Rows of lights l0..l1 of the block-structured U from (nV, nL, nC, K) components."""
    n_v, _, n_c, k = cs.shape
    out = np.zeros((l1 - l0, n_v, n_c, n_v, k), cs.dtype)
    for v in range(n_v):
        out[:, v, :, v, :] = cs[v, l0:l1]
    return out.reshape((l1 - l0) * n_v * n_c, n_v * k)


def read_pvf(r: BinaryReader, signature: str, image_origin: str) -> xr.Dataset:
    """A PVF file (current or legacy) as one block-structured factorisation with a mean."""
    import dask
    import dask.array as da

    magic = r.i32("PVF magic")
    if magic == PVF_LEGACY_MAGIC:
        h = BonnHeader(signature=signature, meta_version=0)
        n_comp = r.u32("component count")
        read_extent(r, h)
        n_slots = r.u32("view slots")
        read_sampling_block(r, h)
    else:
        r.fh.seek(-4, 1)
        h = read_common_header(r, signature)
        n_comp = r.u32("component count")
        n_slots = r.u32("view slots")
    if n_slots != h.n_views:
        raise r.fail("view slots", f"is {n_slots}, expected one per view ({h.n_views})")
    n_l, n_v, n_c = h.n_lights, h.n_views, h.n_channels
    dim_expected = n_c * n_l
    texels = h.width * h.height
    slots = []
    for v in range(n_slots):
        label = f"view {v}"
        size = r.u8(f"{label} scalar size")
        if size not in SCALAR_DTYPES:
            raise r.fail(f"{label} scalar size", f"is {size}, expected 2 (half), 4 or 8")
        dtype = SCALAR_DTYPES[size]
        k = r.u32(f"{label} component count")
        n_w = r.u32(f"{label} weight count")
        dim = r.u32(f"{label} dimension")
        if (n_w, dim) != (texels, dim_expected):
            raise r.fail(
                f"{label} dimension",
                f"weights x dimension is {n_w} x {dim}, expected width x height = {texels} "
                f"and channels x lights = {dim_expected} (transposed PVF is not supported)",
            )
        if k == 0 or k > min(n_w, dim) or k > max(n_comp, 1):
            raise r.fail(f"{label} component count", f"k = {k} is not in 1..min({n_w}, {dim})")
        r.array(dtype, k, f"{label} eigenvalues")
        mean = r.array(dtype, dim, f"{label} mean")
        comps = r.array(dtype, dim * k, f"{label} components").reshape(dim, k)
        weights = r.array(dtype, n_w * k, f"{label} weights").reshape(n_w, k)
        for name, arr in (("mean", mean), ("components", comps), ("weights", weights)):
            bad = int(np.count_nonzero(~np.isfinite(arr)))
            if bad:
                raise FormatError(
                    f"{r.path}: {label} variable {name!r}: {bad} values are NaN or Inf"
                )
        slots.append((mean, comps, weights))
    k_max = max(c.shape[1] for _, c, _ in slots)
    dtype = np.dtype(np.float64) if slots[0][1].dtype == np.float64 else np.dtype(np.float32)
    cs = np.zeros((n_v, n_l, n_c, k_max), dtype)
    means = np.zeros((n_l, n_v, n_c), dtype)
    S = np.zeros(n_v * k_max, dtype)
    V = np.zeros((n_v * k_max, h.height, h.width), dtype)
    for v, (mean, comps, weights) in enumerate(slots):
        k = comps.shape[1]
        # Bonn index within a view: channel + nC * light
        cs[v, :, :, :k] = comps.reshape(n_l, n_c, k)
        means[:, v, :] = mean.reshape(n_l, n_c)
        s64, vv = _split_sv(np.linalg.norm(weights.astype(np.float64), axis=0), weights, dtype)
        S[v * k_max : v * k_max + k] = s64
        V[v * k_max : v * k_max + k] = _spatial(vv, h, image_origin)
    step = max(1, min(n_l, (64 << 20) // max(1, n_v * n_c * n_v * k_max * dtype.itemsize)))
    blocks = []
    for l0 in range(0, n_l, step):
        l1 = min(n_l, l0 + step)
        shape = ((l1 - l0) * n_v * n_c, n_v * k_max)
        blocks.append(da.from_delayed(dask.delayed(_pvf_u_block)(cs, l0, l1), shape, dtype))
    U = da.concatenate(blocks, axis=0)[None]
    attrs = _common_attrs(h, r.path, image_origin)
    rank = np.array([n_v * k_max], np.int32)
    model = get_color_model("rgb")
    return _dataset(h, U, S[None], V[None], rank, model, attrs, mean=means.reshape(1, -1))


# --------------------------------------------------------------------------- writing


def _model_of(ds: Any, file: Path) -> ColorModel:
    if "color_model" in ds.attrs:
        return color_model_from_config(ds.attrs["color_model"])
    by_space = {"linear_rgb": "rgb", "spectral": "rgb", "yuv": "yuv", "ycocg": "ycocg"}
    by_space["yuv_log"] = "yuv_log"
    space = str(ds.attrs.get("color_space", "linear_rgb"))
    if space not in by_space:
        raise FormatError(f"{where(file)}: cannot tell the colour model of color_space {space!r}")
    return get_color_model(by_space[space])


def _iter_rows_of_v(v_var: Any, g: int, k: int, image_origin: str, max_bytes: int = 32 << 20):
    """Yield (k, ny, x) float64 blocks of V[g, :k] in file row order (first scan line first)."""
    height, width = int(v_var.shape[2]), int(v_var.shape[3])
    step = max(1, max_bytes // max(1, 8 * k * width))
    for y0 in range(0, height, step):
        y1 = min(height, y0 + step)
        if image_origin == "bottom-left":  # file row i is texel row height-1-i
            block = np.asarray(v_var[g, :k, height - y1 : height - y0, :], np.float64)[:, ::-1]
        else:
            block = np.asarray(v_var[g, :k, y0:y1, :], np.float64)
        yield block


def _svd_record(
    fh: Any, U_g: np.ndarray, s: np.ndarray, v_var: Any, g: int, k: int, origin: str, dtype: Any
) -> None:
    """Write one (scalar size, k, rows, cols, S, U, S*V) record."""
    import struct

    rows = U_g.shape[0]
    cols = int(v_var.shape[2]) * int(v_var.shape[3])
    fh.write(struct.pack("<BIII", dtype.itemsize, k, rows, cols))
    fh.write(to_half_checked(s[:k], f"group {g} S", dtype).tobytes())
    fh.write(np.ascontiguousarray(to_half_checked(U_g, f"group {g} U", dtype)).tobytes())
    for block in _iter_rows_of_v(v_var, g, k, origin):
        sv = block.reshape(k, -1).T * s[:k]  # (texels, k), row-major
        fh.write(np.ascontiguousarray(to_half_checked(sv, f"group {g} S*V", dtype)).tobytes())


def _prepare(ds: Any, path: Path, scalar_size: int) -> tuple[np.dtype, str]:
    if ds.attrs.get("cgstore_kind") != "btf_factors":
        raise FormatError(
            f"{path}: DFMF/FMF files hold factorised BTFs; got a "
            f"{ds.attrs.get('cgstore_kind')!r} dataset (compress it first with "
            "`cgstore btf compress`)"
        )
    if scalar_size not in SCALAR_DTYPES:
        raise FormatError(f"scalar_size must be 2 (half), 4 or 8, got {scalar_size}")
    origin = check_origin(str(ds.attrs.get("image_origin", "top-left")))
    if "mean" in ds.variables and np.any(np.asarray(ds["mean"].values) != 0):
        raise FormatError(
            f"{path}: DFMF and FMF store uncentred factorisations; this dataset has a non-zero "
            "'mean' (fold it into the factors first)"
        )
    return SCALAR_DTYPES[scalar_size], origin


def write_dfmf(fh: Any, ds: Any, path: Path, *, scalar_size: int = 2) -> None:
    """Write a per-channel ``btf_factors`` dataset as DFMF into the open file ``fh``."""
    import struct

    dtype, origin = _prepare(ds, path, scalar_size)
    if int(np.ravel(ds.attrs["channels_per_group"])[0]) != 1:
        raise FormatError(
            f"{path}: DFMF stores one factorisation per channel; this dataset has "
            f"{ds.attrs['channels_per_group']} channels per group (write it as FMF: "
            "layout='fmf')"
        )
    model = _model_of(ds, path)
    if getattr(model, "eps", BONN_EPS) != BONN_EPS:
        raise FormatError(
            f"{path}: Bonn tools assume eps = {BONN_EPS} for the log colour models; this "
            f"dataset uses eps = {model.eps}"
        )
    h = header_from_dataset(ds, "!DFMF08FCR")
    if model.name == "pca":
        color_mean = np.asarray(model.mean, np.float32)
        color_matrix = np.asarray(model.matrix, np.float32)
    else:
        color_mean = np.asarray(ds.attrs.get("bonn_color_mean", [0.0] * 3), np.float32).ravel()
        raw = ds.attrs.get("bonn_color_matrix")
        color_matrix = (
            np.asarray(json.loads(raw), np.float32) if raw else np.eye(3, dtype=np.float32)
        )
    rank = np.asarray(ds["rank"].values, np.int64)
    fh.write(common_header_bytes(h))
    fh.write(struct.pack("<Ii", int(rank.max()), model.bonn_code))
    fh.write(color_mean.astype("<f4").tobytes() + color_matrix.astype("<f4").tobytes())
    n_l, n_v = h.n_lights, h.n_views
    for g in range(int(ds.sizes["group"])):
        k = int(rank[g])
        u = np.asarray(ds["U"][g, :, :k].values, np.float64)
        u_file = u.reshape(n_l, n_v, k).transpose(1, 0, 2).reshape(n_l * n_v, k)
        s = np.asarray(ds["S"][g].values, np.float64)
        _svd_record(fh, u_file, s, ds["V"].variable, g, k, origin, dtype)


def write_fmf(fh: Any, ds: Any, path: Path, *, scalar_size: int = 2) -> None:
    """Write a one-group ``btf_factors`` dataset as FMF (``!FMF12FCER``, header version 2)."""
    import struct

    dtype, origin = _prepare(ds, path, scalar_size)
    if int(ds.sizes["group"]) != 1:
        raise FormatError(
            f"{path}: FMF stores one factorisation for all channels; this dataset has "
            f"{ds.sizes['group']} groups (write it as DFMF: layout='dfmf')"
        )
    model = _model_of(ds, path)
    if model.name not in ("rgb", "rgb_log") or getattr(model, "eps", BONN_EPS) != BONN_EPS:
        raise FormatError(
            f"{path}: FMF stores linear values or log(x + {BONN_EPS}); colour model "
            f"{model.config()} cannot be written as FMF (use DFMF)"
        )
    h = header_from_dataset(ds, "!FMF12FCER")
    k = int(np.asarray(ds["rank"].values)[0])
    fh.write(common_header_bytes(h))
    fh.write(struct.pack("<BI", 2, 1 if model.name == "rgb_log" else 0))
    fh.write(struct.pack("<II", 0, 0))  # no height map
    fh.write(struct.pack("<I", k))
    n_l, n_v, n_c = h.n_lights, h.n_views, h.n_channels
    u = np.asarray(ds["U"][0, :, :k].values, np.float64)
    u_file = u.reshape(n_l, n_v, n_c, k).transpose(1, 0, 2, 3).reshape(-1, k)
    s = np.asarray(ds["S"][0].values, np.float64)
    _svd_record(fh, u_file, s, ds["V"].variable, 0, k, origin, dtype)
