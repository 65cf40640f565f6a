"""Bounds-checked binary reading and writing shared by the Bonn BTF formats.

Every Bonn BTF file (btflib, UBO2014) is little-endian and starts with a
signature, then (for all but the legacy PVF) a *meta-data block* whose first
u32 is the block's own size in bytes (counting that u32), a u32 version and
version-dependent fields:

===========  ============================================================
version >= 1  3 x 80 chars (measurement setup, image sensor, light source),
              f32 pixels per mm, 3 x f32 RGB scale factor
version >= 2  u32 cosine flag (cos(theta_light) already multiplied in)
version >= 3  u32 length + chars: the measurement XML
version >= 4  u32 channel count, then per channel u32 length + chars
===========  ============================================================

then the *sampling block*: u32 number of views, per view its (theta, phi)
as two f32 in radians followed by u32 number of lights and (theta, phi) f32
per light; then u32 width, u32 height (texels); and, for signatures ending
in ``R``, the *rotations block*: u32 count and count 3 x 3 f32 matrices
(row-major).

:class:`BinaryReader` checks every length a header claims against the bytes
that remain in the file *before* allocating anything, and raises
:class:`~formats.errors.FormatError` naming the file and the field.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..color_models import LINEAR_RGB_NAMES
from ..errors import FormatError

#: Bonn scalar sizes -> little-endian dtypes (2 = IEEE half).
SCALAR_DTYPES = {2: np.dtype("<f2"), 4: np.dtype("<f4"), 8: np.dtype("<f8")}


class BinaryReader:
    """A little-endian cursor over an open binary file with bounds checks.

    Parameters
    ----------
    fh
        File opened in binary mode.
    path
        Its name, for messages.
    """

    def __init__(self, fh: IO[bytes], path: Path) -> None:
        self.fh = fh
        self.path = path
        self.size = os.fstat(fh.fileno()).st_size

    @property
    def pos(self) -> int:
        """Current byte offset."""
        return self.fh.tell()

    @property
    def remaining(self) -> int:
        """Bytes left after the current offset."""
        return self.size - self.pos

    def fail(self, field_name: str, message: str) -> FormatError:
        """A :class:`FormatError` naming the file, the field and its offset."""
        return FormatError(f"{self.path}: field {field_name!r} at byte {self.pos}: {message}")

    def need(self, nbytes: int, field_name: str) -> None:
        """Raise unless ``nbytes`` bytes remain (checked before any allocation)."""
        if nbytes < 0 or nbytes > self.remaining:
            raise self.fail(
                field_name,
                f"needs {nbytes} bytes but the file has only {self.remaining} left "
                f"(file size {self.size}); the file is truncated or the header is corrupt",
            )

    def bytes(self, n: int, field_name: str) -> bytes:
        """Read exactly ``n`` raw bytes."""
        self.need(n, field_name)
        return self.fh.read(n)

    def unpack(self, fmt: str, field_name: str) -> tuple[Any, ...]:
        """Read a little-endian ``struct`` format."""
        fmt = "<" + fmt
        return struct.unpack(fmt, self.bytes(struct.calcsize(fmt), field_name))

    def u8(self, field_name: str) -> int:
        """Read a u8."""
        return int(self.unpack("B", field_name)[0])

    def u32(self, field_name: str) -> int:
        """Read a u32."""
        return int(self.unpack("I", field_name)[0])

    def i32(self, field_name: str) -> int:
        """Read an i32."""
        return int(self.unpack("i", field_name)[0])

    def array(self, dtype: Any, count: int, field_name: str) -> np.ndarray:
        """Read ``count`` scalars of little-endian ``dtype`` after checking the size."""
        dtype = np.dtype(dtype).newbyteorder("<")
        self.need(count * dtype.itemsize, field_name)
        out = np.fromfile(self.fh, dtype=dtype, count=count)
        if out.size != count:  # the file shrank under us
            raise self.fail(field_name, f"expected {count} values, read {out.size}")
        return out

    def string(self, n: int, field_name: str) -> str:
        """Read ``n`` chars (latin-1, trailing NULs stripped)."""
        return self.bytes(n, field_name).split(b"\0", 1)[0].decode("latin-1")

    def skip(self, n: int, field_name: str) -> None:
        """Skip ``n`` bytes after checking they exist."""
        self.need(n, field_name)
        self.fh.seek(n, os.SEEK_CUR)


@dataclass
class BonnHeader:
    """What the common header of a Bonn BTF file says.

    Attributes
    ----------
    signature
        The file's signature (e.g. ``"!DFMF08FCR"``).
    meta_version
        Version of the meta-data block (0 for the legacy PVF without one).
    channel_names
        Channel names (``R, G, B`` before version 4).
    view_theta, view_phi
        (nViews,) view directions [rad].
    light_theta, light_phi
        (nLights,) light directions of the first view [rad] (Bonn files use
        one light list for every view; a file whose views differ in their
        light count is rejected).
    width, height
        Texture size in texels.
    rotations
        (nRot, 3, 3) local-frame rotations (row-major as stored), may be empty.
    """

    signature: str
    meta_version: int = 4
    measurement_setup: str = ""
    image_sensor: str = ""
    light_source: str = ""
    ppmm: float = 0.0
    rgb_scale_factor: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cosine_flag: int = 0
    xml: str = ""
    channel_names: list[str] = field(default_factory=lambda: list(LINEAR_RGB_NAMES))
    view_theta: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    view_phi: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    light_theta: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    light_phi: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    width: int = 0
    height: int = 0
    rotations: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3), np.float32))

    @property
    def n_channels(self) -> int:
        """Number of colour channels."""
        return len(self.channel_names)

    @property
    def n_views(self) -> int:
        """Number of view directions."""
        return int(self.view_theta.size)

    @property
    def n_lights(self) -> int:
        """Number of light directions."""
        return int(self.light_theta.size)

    def attrs(self) -> dict[str, Any]:
        """Attributes that carry the header into a dataset (and back to a writer)."""
        out: dict[str, Any] = {
            "bonn_signature": self.signature,
            "bonn_meta_version": int(self.meta_version),
            "bonn_measurement_setup": self.measurement_setup,
            "bonn_image_sensor": self.image_sensor,
            "bonn_light_source": self.light_source,
            "bonn_ppmm": float(self.ppmm),
            "bonn_rgb_scale_factor": [float(v) for v in self.rgb_scale_factor],
            "bonn_cosine_flag": int(self.cosine_flag),
        }
        if self.xml:
            out["bonn_xml"] = self.xml
        if len(self.rotations):
            out["bonn_rotations"] = json_rotations(self.rotations)
        return out


def json_rotations(rotations: np.ndarray) -> str:
    """Rotations as a JSON string (nested lists)."""
    import json

    return json.dumps(np.asarray(rotations, dtype=np.float64).tolist())


def read_meta_block(r: BinaryReader, h: BonnHeader) -> None:
    """Parse the meta-data block at the cursor into ``h`` (see the module table)."""
    start = r.pos
    size = r.u32("meta-data size")
    if size < 8 or size - 4 > r.remaining:
        raise FormatError(
            f"{r.path}: field 'meta-data size' at byte {start}: the block claims {size} bytes "
            f"but {r.remaining + 4} remain in the file (expected at least 264)"
        )
    end = start + size
    version = r.u32("meta-data version")
    if not 1 <= version <= 4:
        raise FormatError(
            f"{r.path}: field 'meta-data version' at byte {start + 4}: {version} is not a "
            "known version (1 to 4)"
        )
    h.meta_version = version
    h.measurement_setup = r.string(80, "measurement setup")
    h.image_sensor = r.string(80, "image sensor")
    h.light_source = r.string(80, "light source")
    (h.ppmm,) = r.unpack("f", "pixels per mm")
    h.rgb_scale_factor = tuple(float(v) for v in r.unpack("3f", "rgb scale factor"))  # type: ignore[assignment]
    if version > 1:
        h.cosine_flag = r.u32("cosine flag")
    if version > 2:
        n = r.u32("xml size")
        if r.pos + n > end:
            raise r.fail("xml size", f"{n} bytes do not fit in the {size}-byte meta-data block")
        h.xml = r.bytes(n, "xml").decode("utf-8", errors="replace")
    if version > 3:
        n_channels = r.u32("channel count")
        if n_channels == 0 or r.pos + 4 * n_channels > end:
            raise r.fail(
                "channel count", f"{n_channels} channels do not fit in the meta-data block"
            )
        names = []
        for c in range(n_channels):
            n = r.u32(f"channel {c} name length")
            if r.pos + n > end:
                raise r.fail(f"channel {c} name length", f"{n} bytes overrun the meta-data block")
            names.append(r.string(n, f"channel {c} name") or f"C{c}")
        h.channel_names = names
    if r.pos != end:
        raise FormatError(
            f"{r.path}: field 'meta-data size' at byte {start}: says {size} bytes but the "
            f"version-{version} fields take {r.pos - start}; the header is corrupt"
        )


def read_sampling_block(r: BinaryReader, h: BonnHeader) -> None:
    """Parse the bidirectional sampling block at the cursor into ``h``."""
    n_views = r.u32("view count")
    if n_views == 0:
        raise r.fail("view count", "is 0, expected at least one view")
    r.need(12 * n_views, "view directions")  # 2 f32 + u32 per view at least
    view = np.empty((n_views, 2), np.float32)
    lights = None
    for v in range(n_views):
        view[v] = r.array("<f4", 2, f"view {v} direction")
        n_lights = r.u32(f"view {v} light count")
        if lights is None:
            if n_lights == 0:
                raise r.fail(f"view {v} light count", "is 0, expected at least one light")
            lights = r.array("<f4", 2 * n_lights, f"view {v} light directions").reshape(-1, 2)
        elif n_lights != len(lights):
            raise r.fail(
                f"view {v} light count",
                f"is {n_lights} but view 0 has {len(lights)}; only one light list for all "
                "views (a tensor-product sampling) is supported",
            )
        else:
            r.skip(8 * n_lights, f"view {v} light directions")
    assert lights is not None
    h.view_theta, h.view_phi = view[:, 0].copy(), view[:, 1].copy()
    h.light_theta, h.light_phi = lights[:, 0].copy(), lights[:, 1].copy()


def read_extent(r: BinaryReader, h: BonnHeader) -> None:
    """Parse the u32 width and height."""
    h.width = r.u32("width")
    h.height = r.u32("height")
    if h.width == 0 or h.height == 0:
        raise r.fail("width", f"texture size {h.width} x {h.height} is empty")


def read_rotations(r: BinaryReader, h: BonnHeader) -> None:
    """Parse the rotations block (u32 count, count x 9 f32)."""
    n = r.u32("rotation count")
    h.rotations = r.array("<f4", 9 * n, "rotations").reshape(n, 3, 3)


def read_common_header(r: BinaryReader, signature: str) -> BonnHeader:
    """Meta data, sampling, extent and (signature ending in R) rotations."""
    h = BonnHeader(signature=signature)
    read_meta_block(r, h)
    read_sampling_block(r, h)
    read_extent(r, h)
    if signature.endswith("R"):
        read_rotations(r, h)
    return h


# --------------------------------------------------------------------------- writing


def _chars(text: str, n: int, name: str) -> bytes:
    raw = text.encode("latin-1", errors="replace")
    if len(raw) > n:
        raise FormatError(f"Bonn meta data: {name} is {len(raw)} bytes, at most {n} fit")
    return raw.ljust(n, b"\0")


def meta_block_bytes(h: BonnHeader) -> bytes:
    """The version-4 meta-data block for ``h`` (size field included)."""
    body = b"".join(
        [
            struct.pack("<I", 4),
            _chars(h.measurement_setup, 80, "measurement setup"),
            _chars(h.image_sensor, 80, "image sensor"),
            _chars(h.light_source, 80, "light source"),
            struct.pack("<f3f", h.ppmm, *h.rgb_scale_factor),
            struct.pack("<I", int(h.cosine_flag)),
        ]
    )
    xml = h.xml.encode("utf-8")
    body += struct.pack("<I", len(xml)) + xml
    body += struct.pack("<I", len(h.channel_names))
    for name in h.channel_names:
        raw = name.encode("latin-1", errors="replace")
        body += struct.pack("<I", len(raw)) + raw
    return struct.pack("<I", len(body) + 4) + body


def sampling_block_bytes(h: BonnHeader) -> bytes:
    """The sampling block: every view followed by the one light list."""
    lights = np.stack([h.light_theta, h.light_phi], axis=1).astype("<f4").tobytes()
    parts = [struct.pack("<I", h.n_views)]
    for t, p in zip(h.view_theta, h.view_phi, strict=True):
        parts.append(struct.pack("<2fI", float(t), float(p), h.n_lights) + lights)
    return b"".join(parts)


def common_header_bytes(h: BonnHeader) -> bytes:
    """Signature, meta data, sampling, extent and (if R) rotations."""
    out = h.signature.encode("ascii") + meta_block_bytes(h) + sampling_block_bytes(h)
    out += struct.pack("<II", h.width, h.height)
    if h.signature.endswith("R"):
        out += rotations_bytes(h)
    return out


def rotations_bytes(h: BonnHeader) -> bytes:
    """The rotations block."""
    rot = np.asarray(h.rotations, dtype="<f4").reshape(-1, 3, 3)
    return struct.pack("<I", len(rot)) + rot.tobytes()


def header_from_dataset(ds: Any, signature: str) -> BonnHeader:
    """A :class:`BonnHeader` from a btf/btf_factors dataset (Bonn attrs if present)."""
    import json

    a = ds.attrs
    rotations = np.zeros((0, 3, 3), np.float32)
    if "bonn_rotations" in a:
        rotations = np.asarray(json.loads(a["bonn_rotations"]), np.float32).reshape(-1, 3, 3)
    scale = a.get("bonn_rgb_scale_factor", (1.0, 1.0, 1.0))
    if isinstance(scale, str):
        scale = json.loads(scale)
    return BonnHeader(
        signature=signature,
        measurement_setup=str(a.get("bonn_measurement_setup", "")),
        image_sensor=str(a.get("bonn_image_sensor", "")),
        light_source=str(a.get("bonn_light_source", "")),
        ppmm=float(np.ravel(a.get("bonn_ppmm", 0.0))[0]),
        rgb_scale_factor=tuple(float(v) for v in np.ravel(scale)),  # type: ignore[arg-type]
        cosine_flag=int(np.ravel(a.get("bonn_cosine_flag", 0))[0]),
        xml=str(a.get("bonn_xml", "")),
        channel_names=[str(c) for c in ds["channel"].values],
        view_theta=np.asarray(ds["view_theta"].values, np.float32),
        view_phi=np.asarray(ds["view_phi"].values, np.float32),
        light_theta=np.asarray(ds["light_theta"].values, np.float32),
        light_phi=np.asarray(ds["light_phi"].values, np.float32),
        width=int(ds.sizes["x"]),
        height=int(ds.sizes["y"]),
        rotations=rotations,
    )


def to_half_checked(values: np.ndarray, what: str, dtype: np.dtype) -> np.ndarray:
    """Cast to the file's scalar type; overflow to Inf or NaN is an error."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.asarray(values).astype(dtype)
    bad = ~np.isfinite(out)
    if bad.any():
        worst = float(np.nanmax(np.abs(np.asarray(values, dtype=np.float64))))
        raise FormatError(
            f"Bonn writer: {what} has {int(bad.sum())} values that are not finite in "
            f"{dtype.itemsize * 8}-bit floats (largest magnitude {worst:.6g}); "
            "write with scalar_size=4"
        )
    return out
