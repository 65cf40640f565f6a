"""Header against parameters in a C3D file, reconciled by the rules of the C3D specification.

The C3D header repeats values of the parameter section so that simple tools
can skip it; the specification (c3d.org, "Notes for programmers - C3D
header", "POINT:DATA_START", "Reading the frame count") makes the
**parameter section the master record**:

- the data section starts at block ``POINT:DATA_START`` (unsigned 16-bit);
  a header word 9 that differs (0 in damaged files) is replaced by it;
- the parameter section runs from the header's parameter block up to the
  data start; a parameter-section header that declares fewer blocks (so
  libraries stop early and lose whole groups) is corrected to the real count
  when the records continue past the declared end;
- the frame count is ``POINT:FRAMES`` (unsigned; 65535 defers to
  ``POINT:LONG_FRAMES``). It must equal the header's frame range
  ``last - first + 1`` (header words 4 and 5) and fit in the file: the two
  libraries read the header range, so a disagreement cannot be resolved
  without guessing which one is wrong, and the file is refused.

:func:`reconcile` returns the file's bytes with the header corrected (or
``None`` when nothing needed it) and one note per correction, which the
reader stores and warns about.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError


@dataclass
class Reconciled:
    """A C3D file's bytes after reconciliation."""

    data: bytes | None  # corrected copy; None: the file is consistent as it is
    notes: list[str] = field(default_factory=list)
    data_block: int = 0
    parameter_blocks: int = 0
    frames: int = 0


def _dec_float(raw: bytes) -> float:
    """A DEC (VAX F) float as a Python float (the ``c3d`` package's conversion)."""
    try:
        from c3d.c3d import DEC_to_IEEE_BYTES
    except ImportError:  # without the package a DEC float parameter is not needed here
        return float("nan")
    return float(np.asarray(DEC_to_IEEE_BYTES(np.frombuffer(raw, np.uint8))).ravel()[0])


def parameter_values(
    sec: bytes, processor: str, *, base: int = 0
) -> tuple[dict[tuple[str, str], Any], int]:
    """Scalar/first values of the parameters in a parameter section.

    Returns ``({(GROUP, NAME): value}, end)``: integers for int8/int16
    (int16 read unsigned, as the specification extends them), floats for
    float parameters, ``None`` for character data; ``end`` is the byte
    (relative to ``sec``) where the record chain ends.
    """
    order = "<" if processor in ("intel", "dec") else ">"
    groups: dict[int, str] = {}
    raw_params: list[tuple[int, str, int, bytes]] = []
    pos = 4
    while pos + 2 <= len(sec):
        nlen, gid = struct.unpack_from("bb", sec, pos)
        if nlen == 0 or gid == 0:
            break
        n = abs(nlen)
        if pos + 4 + n > len(sec):
            break
        name = sec[pos + 2 : pos + 2 + n].decode("latin-1").upper()
        (offset,) = struct.unpack_from(order + "h", sec, pos + 2 + n)
        body = sec[pos + 4 + n : (pos + 2 + n + offset) if offset > 0 else len(sec)]
        if gid < 0:
            groups[-gid] = name
        elif len(body) >= 2:
            typ, ndim = struct.unpack_from("bB", body, 0)
            raw_params.append((gid, name, typ, body[2 + ndim : 2 + ndim + max(abs(typ), 0)]))
        if offset <= 0:
            pos += 1  # the last record (offset 0) starts here: its block is in use
            break
        pos = pos + 2 + n + offset
    values: dict[tuple[str, str], Any] = {}
    for gid, name, typ, data in raw_params:
        if gid not in groups or len(data) < abs(typ):
            continue
        if typ == 2:
            values[(groups[gid], name)] = struct.unpack(order + "H", data[:2])[0]
        elif typ == 1:
            values[(groups[gid], name)] = data[0]
        elif typ == 4:
            values[(groups[gid], name)] = (
                _dec_float(data[:4]) if processor == "dec" else struct.unpack(order + "f", data)[0]
            )
        else:
            values[(groups[gid], name)] = None
    return values, pos


def reconcile(path: Path, hdr: Any) -> Reconciled:
    """Check the header against the parameter section; correct or refuse (see the module)."""
    raw = path.read_bytes()
    pstart = (hdr.parameter_block - 1) * 512
    order = "<" if hdr.processor in ("intel", "dec") else ">"
    # the parameter section can run at most to the data start (or the end of the file)
    limit = len(raw)
    if hdr.data_block > hdr.parameter_block:
        limit = min(limit, (hdr.data_block - 1) * 512)
    values, end = parameter_values(raw[pstart:limit], hdr.processor)
    notes: list[str] = []
    fixed = bytearray(raw)
    data_block = hdr.data_block
    param_start = values.get(("POINT", "DATA_START"))
    if param_start is None and hdr.data_block <= hdr.parameter_block:
        # the header's own pointer is unusable: look for the parameter past the declared end
        values, end = parameter_values(raw[pstart:], hdr.processor)
        param_start = values.get(("POINT", "DATA_START"))
    if isinstance(param_start, int) and param_start > hdr.parameter_block:
        if param_start != hdr.data_block:
            notes.append(
                f"header word 9 (data start) is {hdr.data_block}, POINT:DATA_START is "
                f"{param_start}: the data section is read from block {param_start}, as the "
                "C3D specification says (the parameter is the master record)"
            )
            struct.pack_into(order + "H", fixed, 16, param_start)
        data_block = param_start
    elif hdr.data_block <= hdr.parameter_block:
        raise FormatError(
            f"{path}: header word 9 (data start) is {hdr.data_block} and POINT:DATA_START is "
            f"{param_start!r}: expected a block after the parameter section (block "
            f"{hdr.parameter_block}); the data section cannot be located"
        )
    real_blocks = data_block - hdr.parameter_block
    chain_blocks = -(-end // 512)  # blocks the record chain actually uses
    if hdr.parameter_blocks < chain_blocks <= real_blocks:
        notes.append(
            f"the parameter section header declares {hdr.parameter_blocks} blocks, its records "
            f"run into block {chain_blocks} of {real_blocks} before the data start (block "
            f"{data_block}): read to the data start"
        )
        fixed[pstart + 2] = min(real_blocks, 255)
    frames = _frame_count(path, hdr, values, raw, data_block)
    changed = bytes(fixed) != raw
    return Reconciled(
        bytes(fixed) if changed else None,
        notes,
        data_block,
        max(hdr.parameter_blocks, min(real_blocks, 255) if changed else hdr.parameter_blocks),
        frames,
    )


def _frame_count(
    path: Path, hdr: Any, values: dict[tuple[str, str], Any], raw: bytes, data_block: int
) -> int:
    header_frames = hdr.last_frame - hdr.first_frame + 1
    pf = values.get(("POINT", "FRAMES"))
    if pf is None:
        return header_frames
    count = int(pf) if not isinstance(pf, float) or np.isfinite(pf) else -1
    if count == 65535 and isinstance(values.get(("POINT", "LONG_FRAMES")), float):
        count = int(values[("POINT", "LONG_FRAMES")])
    used = values.get(("POINT", "USED"), hdr.points)
    word = 4 if hdr.is_float else 2
    per_frame = (4 * int(used or 0) + hdr.analog_per_frame_total) * word
    held = (len(raw) - (data_block - 1) * 512) // per_frame if per_frame else 0
    if count != header_frames:
        raise FormatError(
            f"{path}: POINT:FRAMES is {count} (the C3D frame count, read unsigned) but the "
            f"header's frame range {hdr.first_frame}-{hdr.last_frame} holds {header_frames} "
            f"frames and the data section has room for {held}; the file is inconsistent "
            "(expected POINT:FRAMES = last - first + 1)"
        )
    return count
