"""Read regions of any stored BTF for enlargement: a decoded ``btf`` or a ``btf_factors`` store.

Enlargement needs three things from the full measurement M: the sample region
S (all directions), a few (light, view) images of the target region (the
constraint images) and, for the error, the target region again. A
:class:`BTFSource` gives all of them as linear RGB ``(light, view, channel, y,
x)`` float64 blocks of whole texel rows, whatever is stored:

- a ``btf`` in ``linear_rgb``: an h5py slice of ``reflectance``;
- a ``btf`` in a coded colour space (``yuv_log``, ``yuv``, ...): the slice,
  decoded with the colour model it records;
- a ``btf_factors`` store (what ``cgstore convert`` makes of a Bonn DFMF/FMF
  file): :func:`cgstore.formats.btf_decode.decode_factors` of the rows,
  directions and region asked for, which reads only those rows of U and that
  tile of V. The BTF is never decoded whole.

Memory is bounded by one block (``max_bytes``), not by the BTF.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cgstore.formats.errors import ParameterError, where

#: Kinds a source reads.
SOURCE_KINDS = ("btf", "btf_factors")


@dataclass
class ReadMeter:
    """What the sources read while it was active: blocks, total and largest block [bytes]."""

    blocks: int = 0
    total_bytes: int = 0
    largest_bytes: int = 0


_METERS: list[ReadMeter] = []
_METER_LOCK = threading.Lock()


@contextmanager
def measure_reads() -> Iterator[ReadMeter]:
    """Count every block any :class:`BTFSource` reads (from any thread) inside the block.

    Examples
    --------
    >>> with measure_reads() as meter:
    ...     pass
    >>> meter.largest_bytes
    0
    """
    meter = ReadMeter()
    with _METER_LOCK:
        _METERS.append(meter)
    try:
        yield meter
    finally:
        with _METER_LOCK:
            _METERS.remove(meter)


def _record(nbytes: int) -> None:
    with _METER_LOCK:
        for m in _METERS:
            m.blocks += 1
            m.total_bytes += nbytes
            m.largest_bytes = max(m.largest_bytes, nbytes)


def peak_rss_bytes() -> int:
    """Peak resident memory of this process so far [bytes] (0 where unknown)."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not on Windows
        return 0
    import sys

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


def _attr(value: Any) -> Any:
    return value.decode() if isinstance(value, bytes) else value


@dataclass
class BTFSource:
    """A stored BTF, ``btf`` or ``btf_factors``, read as linear RGB blocks of texel rows.

    Attributes
    ----------
    path, group
        The store and the resolved group.
    kind
        ``"btf"`` or ``"btf_factors"``.
    n_light, n_view, n_channel, height, width
        Sizes of the (decoded) BTF.
    angles
        ``light_theta, light_phi, view_theta, view_phi`` [rad].
    channel
        Decoded channel names (``R, G, B``).
    attrs
        The group's attributes.
    """

    path: str
    group: str
    kind: str
    n_light: int
    n_view: int
    n_channel: int
    height: int
    width: int
    angles: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    channel: list[str]
    attrs: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def open(cls, path: str | os.PathLike, group: str | None) -> BTFSource:
        """Inspect ``path:group`` (``None``: the store's only dataset).

        Raises
        ------
        ParameterError
            The group is neither a ``btf`` nor a ``btf_factors`` dataset.
        """
        from cgstore.formats.btf_decode import model_of
        from cgstore.formats.store import open_h5, resolve_group

        path = os.fspath(path)
        group = resolve_group(path, group)
        with open_h5(path) as f:
            g = f[group]
            attrs = {k: _attr(v) for k, v in g.attrs.items()}
            kind = attrs.get("cgstore_kind")
            if kind not in SOURCE_KINDS:
                raise ParameterError(
                    f"{where(path, group)}: is a {kind!r} dataset, expected a BTF ('btf', or "
                    "'btf_factors' as `cgstore convert` makes of a Bonn DFMF/FMF file)"
                )
            angles = tuple(
                np.asarray(g[v][...], np.float64)
                for v in ("light_theta", "light_phi", "view_theta", "view_phi")
            )
            names = [str(_attr(c)) for c in g["channel"][...]]
            if kind == "btf":
                nl, nv, nc, h, w = g["reflectance"].shape
            else:
                V = g["V"]
                nl, nv = angles[0].size, angles[2].size
                h, w = V.shape[2], V.shape[3]
                nc = len(names)
        channel = names
        if kind == "btf_factors" or attrs.get("color_space") != "linear_rgb":
            channel = model_of(attrs, path, group).decoded_names(names)
        return cls(path, group, kind, nl, nv, nc, h, w, angles, list(channel), attrs)  # type: ignore[arg-type]

    @property
    def location(self) -> str:
        return where(self.path, self.group)

    @property
    def decoded_bytes(self) -> int:
        """Size of the whole BTF decoded to float32 [bytes] (what enlargement never allocates)."""
        return 4 * self.n_light * self.n_view * self.n_channel * self.height * self.width

    def read(
        self,
        ys: slice,
        xs: slice,
        lights: Sequence[int] | None = None,
        views: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Linear RGB ``(lights, views, channel, y, x)`` float64 of rows ``ys``, columns ``xs``."""
        li = np.arange(self.n_light) if lights is None else np.asarray(lights, np.int64)
        vi = np.arange(self.n_view) if views is None else np.asarray(views, np.int64)
        if self.kind == "btf_factors":
            from cgstore.formats.btf_decode import decode_factors

            region = (xs.start, ys.start, xs.stop - xs.start, ys.stop - ys.start)
            out = decode_factors(self.path, self.group, li, vi, region=region, dtype=np.float64)
            _record(out.nbytes)
            return out
        from cgstore.formats.btf_decode import model_of
        from cgstore.formats.store import open_h5

        with open_h5(self.path) as f:
            dset = f[self.group]["reflectance"]
            if lights is None and views is None:
                block = np.asarray(dset[:, :, :, ys, xs], np.float64)
            else:
                block = _select(dset, li, vi, ys, xs, all_lights=lights is None)
        if self.attrs.get("color_space") != "linear_rgb":
            block = model_of(self.attrs, self.path, self.group).decode(block, axis=2)
        _record(block.nbytes)
        return block

    def rows_per_block(self, n_directions: int, width: int, max_bytes: int) -> int:
        """Texel rows of ``width`` texels and ``n_directions`` pairs that fit ``max_bytes``."""
        per_row = 8 * max(n_directions, 1) * self.n_channel * max(width, 1)
        # decoding factors also holds the coded block and its product: count three copies
        copies = 3 if self.kind == "btf_factors" else 2
        return max(1, int(max_bytes // (copies * per_row)))

    def iter_rows(
        self,
        y0: int,
        y1: int,
        xs: slice,
        *,
        lights: Sequence[int] | None = None,
        views: Sequence[int] | None = None,
        max_bytes: int = 64 * 2**20,
    ) -> Iterator[tuple[int, int, np.ndarray]]:
        """``(start, stop, block)`` over texel rows ``y0:y1``, blocks of at most ~``max_bytes``."""
        nl = self.n_light if lights is None else len(lights)
        nv = self.n_view if views is None else len(views)
        step = self.rows_per_block(nl * nv, xs.stop - xs.start, max_bytes)
        for a in range(y0, y1, step):
            b = min(a + step, y1)
            yield a, b, self.read(slice(a, b), xs, lights, views)


def _select(
    dset: Any, li: np.ndarray, vi: np.ndarray, ys: slice, xs: slice, *, all_lights: bool
) -> np.ndarray:
    """``dset[li][:, vi][..., ys, xs]``, one view (all lights) or one image at a time."""
    out = np.empty((li.size, vi.size, dset.shape[2], ys.stop - ys.start, xs.stop - xs.start))
    for b, view in enumerate(vi):
        if all_lights:
            out[:, b] = dset[:, int(view), :, ys, xs]
            continue
        for a, light in enumerate(li):
            out[a, b] = dset[int(light), int(view), :, ys, xs]
    return out
