"""Fixture builders for the gaze-format tests (imported by the test modules beside it)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / ".." / "shared" / "data"


def _group(name: str, gid: int) -> bytes:
    nb = name.encode()
    body = struct.pack("B", 0)
    return struct.pack("bb", len(nb), -gid) + nb + struct.pack(">h", 2 + len(body)) + body


def _param(name: str, gid: int, typ: int, dims: list[int], data: bytes) -> bytes:
    nb = name.encode()
    body = struct.pack("b", typ) + struct.pack("B", len(dims)) + bytes(dims) + data
    body += struct.pack("B", 0)
    return struct.pack("bb", len(nb), gid) + nb + struct.pack(">h", 2 + len(body)) + body


def write_mips_c3d(
    path: Path,
    points_mm: np.ndarray,
    labels: list[str],
    rate: float,
    *,
    residual_bytes: np.ndarray | None = None,
    first_frame: int = 1,
    units: str | None = "mm",
) -> None:
    """Write a minimal big-endian (MIPS/SGI, processor 86) float C3D file.

    ``points_mm`` is (frames, points, 3); NaN marks a missing sample
    (written as residual word -1, coordinates 0, as the standard says);
    ``units=None`` leaves ``POINT:UNITS`` out.
    """
    frames, n, _ = points_mm.shape
    if residual_bytes is None:
        residual_bytes = np.ones((frames, n), dtype=np.int64)
    width = max(len(s) for s in labels)
    label_bytes = b"".join(s.ljust(width).encode() for s in labels)
    records = [
        _group("POINT", 1),
        _param("USED", 1, 2, [], struct.pack(">h", n)),
        _param("FRAMES", 1, 2, [], struct.pack(">h", frames)),
        _param("SCALE", 1, 4, [], struct.pack(">f", -1.0)),
        _param("RATE", 1, 4, [], struct.pack(">f", rate)),
        _param("DATA_START", 1, 2, [], struct.pack(">h", 0)),  # patched below
        *([_param("UNITS", 1, -1, [len(units)], units.encode())] if units else []),
        _param("LABELS", 1, -1, [width, n], label_bytes),
        _group("ANALOG", 2),
        _param("USED", 2, 2, [], struct.pack(">h", 0)),
        _param("RATE", 2, 4, [], struct.pack(">f", 0.0)),
        _param("GEN_SCALE", 2, 4, [], struct.pack(">f", 1.0)),
    ]
    body = b"".join(records) + b"\x00\x00"
    nblocks = (4 + len(body) + 511) // 512
    data_block = 2 + nblocks
    # patch DATA_START value (the int16 right after its header)
    key = b"DATA_START"
    i = body.index(key) + len(key) + 2 + 2
    body = body[:i] + struct.pack(">h", data_block) + body[i + 2 :]
    params = bytes([1, 0x50, nblocks, 86]) + body
    params = params.ljust(nblocks * 512, b"\x00")
    header = struct.pack(
        ">BBHHHHHfHHf",
        2,
        0x50,
        n,
        0,
        first_frame,
        first_frame + frames - 1,
        0,
        -1.0,
        data_block,
        0,
        rate,
    ).ljust(512, b"\x00")
    frames_out = bytearray()
    for f in range(frames):
        for p in range(n):
            xyz = points_mm[f, p]
            if np.any(np.isnan(xyz)):
                frames_out += struct.pack(">ffff", 0.0, 0.0, 0.0, -1.0)
            else:
                word = float(int(residual_bytes[f, p]) & 0xFF)
                frames_out += struct.pack(">ffff", *map(float, xyz), word)
    data = bytes(frames_out)
    data = data.ljust(((len(data) + 511) // 512) * 512, b"\x00")
    path.write_bytes(header + params + data)


def c3d_parameter_offset(raw: bytes, group: str, name: str) -> tuple[int, int, list[int]]:
    """Byte offset, type and dimensions of a parameter's data in a little-endian C3D file.

    Walks the parameter records as the C3D specification lays them out (name
    length, group id, name, offset to the next record, type, dimensions, data).
    """
    start = (raw[0] - 1) * 512
    pos = start + 4
    groups: dict[int, str] = {}
    while True:
        nlen, gid = struct.unpack_from("bb", raw, pos)
        if nlen == 0:
            raise KeyError(f"{group}:{name}")
        n = abs(nlen)
        label = raw[pos + 2 : pos + 2 + n].decode()
        (offset,) = struct.unpack_from("<h", raw, pos + 2 + n)
        body = pos + 4 + n
        if gid < 0:
            groups[-gid] = label
        elif groups.get(gid) == group and label == name:
            typ, ndim = struct.unpack_from("bB", raw, body)
            dims = list(raw[body + 2 : body + 2 + ndim])
            return body + 2 + ndim, typ, dims
        if offset == 0:
            raise KeyError(f"{group}:{name}")
        pos = pos + 2 + n + offset
