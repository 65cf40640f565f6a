"""ParaView/VTK export of stored datasets: ``.pvd`` + ``.vtp`` series, VTKHDF, XDMF sidecar.

All VTK code of cgstore lives in this module, imported inside the functions
that need it (``import formats`` never loads VTK), and nothing public returns
a raw VTK object (the pyvista rule).

Formats (``cgstore export paraview STORE OUT --format ...``):

``pvd``
    One XML PolyData file (``.vtp``, binary, zlib) per frame in ``OUT.stem``/ and
    a ``.pvd`` collection with the times; opens in every ParaView since 3.x
    (including 5.11).
``vtkhdf``
    One VTKHDF 2.0 file with the frames as temporal PolyData (``Steps`` group;
    ParaView >= 5.12 / VTK >= 9.3). Vertex topology is written once and
    replayed for every step through the offsets.
``xdmf``
    An XDMF 2 sidecar (``.xmf``) whose DataItems are hyperslabs of the store's
    own HDF5 datasets (``store.h5:/particles/<name>/position`` ...): nothing is
    copied, the store is the data.

``surfaces=True`` adds, for the exported frames only, a Blinn "blobby"
metaball field (a sum of Gaussians of the liquid/ice particles, by binning
and Gaussian filtering) contoured by VTK (marching cubes, ``vtkContourFilter``)
as a second ``.pvd`` series ``OUT.stem_surface.pvd``.

Exporters are registered per dataset kind and format
(:func:`register_exporter`); another kind (e.g. gaze trials) adds its own
without touching the particle code, and :func:`export_paraview` dispatches on
the group's ``cgstore_kind``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FormatError, StoreError, where
from .store import atomic_file, open_h5, resolve_group

#: Formats of ``cgstore export paraview``.
EXPORT_FORMATS = ("pvd", "vtkhdf", "xdmf")

#: Per-frame particle variables exported as point data (if present).
PARTICLE_FRAME_VARS = ("velocity", "temperature", "density", "phase", "melt_fraction")
#: Static particle variables exported as point data (if present).
PARTICLE_STATIC_VARS = ("mass", "body_id")


@dataclass
class ExportResult:
    """Files written by an export and the frames (indices) they hold."""

    files: list[Path]
    frames: list[int]
    times: list[float] = field(default_factory=list)


Exporter = Callable[..., ExportResult]
FrameCounter = Callable[[Any, Path, str], int]
_EXPORTERS: dict[tuple[str, str], Exporter] = {}
_FRAME_COUNTERS: dict[str, FrameCounter] = {}
_PLUGINS_LOADED = False


def register_exporter(
    kind: str, fmt: str, fn: Exporter, *, frame_count: FrameCounter | None = None
) -> None:
    """Register ``fn(store, group, out, frames, *, surfaces, overwrite)`` for a kind and format.

    ``frame_count(h5_group, path, group) -> int`` tells how many frames a
    dataset of that kind has (default: the length of its ``time`` variable, or
    of its first ``time_*`` clock).
    Exporters of other kinds live in modules ``formats/paraview_<name>.py``,
    imported on the first export. Raises ``ValueError`` on a collision (as
    pyvista's reader registry does).
    """
    if (kind, fmt) in _EXPORTERS:
        raise ValueError(f"an exporter for kind {kind!r} and format {fmt!r} is registered already")
    _EXPORTERS[(kind, fmt)] = fn
    if frame_count is not None:
        _FRAME_COUNTERS[kind] = frame_count


def _load_plugins() -> None:
    """Import every ``formats.paraview_*`` module once (they register their exporters)."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    import importlib
    import pkgutil

    from cgstore import formats

    _PLUGINS_LOADED = True
    for info in pkgutil.iter_modules(formats.__path__):
        if info.name.startswith("paraview_"):
            importlib.import_module(f"cgstore.formats.{info.name}")


def parse_frames(spec: str | Sequence[int] | None, n_frames: int) -> list[int]:
    """Frame indices from ``None`` (all), a sequence, or text such as ``"0:10:2"``, ``"0,5,-1"``.

    Examples
    --------
    >>> parse_frames("0:6:2", 10), parse_frames("1,-1", 10), parse_frames(None, 3)
    ([0, 2, 4], [1, 9], [0, 1, 2])
    """
    if spec is None:
        return list(range(n_frames))
    if isinstance(spec, str):
        out: list[int] = []
        for part in spec.split(","):
            part = part.strip()
            if not part:
                continue
            try:
                if ":" in part:
                    bits = [int(b) if b.strip() else None for b in part.split(":")]
                    out.extend(range(n_frames)[slice(*bits)])
                else:
                    out.append(int(part))
            except ValueError:
                raise FormatError(
                    f"--frames {spec!r}: expected indices or slices like '0:10:2' or '0,5,-1'"
                ) from None
        spec = out
    frames = []
    for f in spec:
        f = int(f)
        g = f + n_frames if f < 0 else f
        if not 0 <= g < n_frames:
            raise FormatError(f"frame {f} is out of range: the run has {n_frames} frames")
        frames.append(g)
    return frames


def export_paraview(
    store_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    fmt: str = "pvd",
    group: str | None = None,
    frames: str | Sequence[int] | None = None,
    surfaces: bool = False,
    overwrite: bool = False,
) -> ExportResult:
    """Export a stored dataset for ParaView.

    Parameters
    ----------
    store_path
        cgstore file.
    out
        Output file (``.pvd``, ``.vtkhdf``/``.hdf``, ``.xmf``); series files go beside it.
    fmt
        One of :data:`EXPORT_FORMATS`.
    group
        Dataset group (default: the store's only one).
    frames
        Frames to export (see :func:`parse_frames`), default all.
    surfaces
        Also build metaball surfaces of the exported frames.
    overwrite
        Replace existing output files.

    Examples
    --------
    >>> import tempfile, os
    >>> from sims.sph.scenes import dam_break
    >>> from sims.sph.run import run_scene
    >>> d = tempfile.mkdtemp()
    >>> sc = dam_break(resolution=4); sc["output"] = {"steps": 2, "frame_every": 1}
    >>> _ = run_scene(sc, os.path.join(d, "db.h5"))
    >>> export_paraview(os.path.join(d, "db.h5"), os.path.join(d, "db.pvd")).frames
    [0, 1, 2]
    """
    if fmt not in EXPORT_FORMATS:
        raise FormatError(
            f"unknown ParaView format {fmt!r}; choose one of {', '.join(EXPORT_FORMATS)}"
        )
    store_path = Path(store_path)
    group = resolve_group(store_path, group)
    _load_plugins()
    with open_h5(store_path) as f:
        kind = f[group].attrs.get("cgstore_kind")
        kind = kind.decode() if isinstance(kind, bytes) else str(kind)
    fn = _EXPORTERS.get((kind, fmt))
    if fn is None:
        known = sorted({k for k, _ in _EXPORTERS})
        raise FormatError(
            f"{where(store_path, group)}: no ParaView {fmt} exporter for kind {kind!r} "
            f"(exporters exist for: {', '.join(known)})"
        )
    with open_h5(store_path) as f:
        n_frames = _FRAME_COUNTERS.get(kind, _n_frames)(f[group], store_path, group)
    idx = parse_frames(frames, n_frames)
    if not idx:
        raise FormatError(f"{where(store_path, group)}: no frames selected to export")
    return fn(store_path, group, Path(out), idx, surfaces=surfaces, overwrite=overwrite)


# --------------------------------------------------------------------------- reading frames


def _n_frames(g: Any, path: Path, group: str) -> int:
    """Frames of a dataset: the length of ``time``, else of its first ``time_*`` clock."""
    if "time" in g:
        return int(g["time"].shape[0])
    clocks = sorted(n for n in g if n.startswith("time_") and len(g[n].shape) == 1)
    if clocks:
        return int(g[clocks[0]].shape[0])
    raise StoreError(f"{where(path, group, 'time')}: missing, cannot export frames")


@dataclass
class _Frame:
    time: float
    points: np.ndarray
    data: dict[str, np.ndarray]


def _read_frames(path: Path, group: str, frames: list[int]) -> Any:
    """Yield one :class:`_Frame` at a time (bounded memory)."""
    with open_h5(path) as f:
        g = f[group]
        static = {n: g[n][...] for n in PARTICLE_STATIC_VARS if n in g}
        times = g["time"][...]
        for i in frames:
            data = {n: g[n][i] for n in PARTICLE_FRAME_VARS if n in g}
            data.update(static)
            yield _Frame(float(times[i]), np.asarray(g["position"][i], np.float32), data)


# --------------------------------------------------------------------------- VTK objects


def _polydata(points: np.ndarray, data: dict[str, np.ndarray]) -> Any:
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    n = len(points)
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, np.float32), deep=True))
    cells = vtkCellArray()
    offsets = numpy_to_vtkIdTypeArray(np.arange(n + 1, dtype=np.int64), deep=True)
    conn = numpy_to_vtkIdTypeArray(np.arange(n, dtype=np.int64), deep=True)
    cells.SetData(offsets, conn)
    poly = vtkPolyData()
    poly.SetPoints(pts)
    poly.SetVerts(cells)
    for name, arr in data.items():
        a = np.ascontiguousarray(arr)
        if a.dtype == np.int8:
            a = a.astype(np.int32)  # VTK's char arrays are shown as text in ParaView
        va = numpy_to_vtk(a, deep=True)
        va.SetName(name)
        poly.GetPointData().AddArray(va)
    return poly


def _write_vtp(poly: Any, path: Path, overwrite: bool) -> None:
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    with atomic_file(path, overwrite=overwrite) as tmp:
        w = vtkXMLPolyDataWriter()
        w.SetFileName(str(tmp))
        w.SetInputData(poly)
        w.SetDataModeToAppended()
        w.SetCompressorTypeToZLib()
        w.EncodeAppendedDataOff()
        if w.Write() != 1:
            raise StoreError(f"{path}: VTK could not write the file")


def _write_pvd(path: Path, entries: list[tuple[float, str]], overwrite: bool) -> None:
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, rel in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0", file=rel)
    ET.indent(root)
    with atomic_file(path, overwrite=overwrite) as tmp:
        ET.ElementTree(root).write(tmp, xml_declaration=True, encoding="utf-8")


# --------------------------------------------------------------------------- surfaces


def metaball_surface(
    points: np.ndarray, spacing: float, *, radius_factor: float = 1.0, level: float = 0.5
) -> Any:
    """Iso-surface (polydata, VTK) of a Gaussian metaball field of ``points`` (n, 3) in m.

    The field is ``sum_i exp(-|x - x_i|^2 / (2 s^2))`` with ``s = radius_factor *
    spacing``, sampled on a grid of half the spacing, contoured at ``level``
    times the field of a uniform lattice of particles.
    """
    from scipy.ndimage import gaussian_filter
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkFiltersCore import vtkContourFilter

    cell = spacing / 2.0
    s = radius_factor * spacing
    pad = 3.0 * s + cell
    lo = points.min(axis=0) - pad
    hi = points.max(axis=0) + pad
    flat = (points.max(axis=0) - points.min(axis=0)) < 1e-12
    lo[flat] = points.min(axis=0)[flat]
    hi[flat] = points.min(axis=0)[flat]
    shape = np.maximum(1, np.ceil((hi - lo) / cell).astype(int) + 1)
    edges = [lo[k] + (np.arange(shape[k] + 1) - 0.5) * cell for k in range(3)]
    hist, _ = np.histogramdd(points, bins=edges)
    sig = [0.0 if flat[k] else s / cell for k in range(3)]
    field_ = gaussian_filter(hist, sig, mode="constant", truncate=3.0)
    dim = int((~flat).sum())
    # a full lattice of spacing `spacing` gives (spacing/cell)^-dim particles per cell
    full = (cell / spacing) ** dim
    img = vtkImageData()
    img.SetDimensions(*[int(v) for v in shape])
    img.SetOrigin(*lo)
    img.SetSpacing(cell, cell, cell)
    arr = numpy_to_vtk(np.ascontiguousarray(field_.ravel(order="F") / full), deep=True)
    arr.SetName("metaball")
    img.GetPointData().SetScalars(arr)
    cf = vtkContourFilter()
    cf.SetInputData(img)
    cf.SetValue(0, level)
    cf.Update()
    return cf.GetOutput()


def _surface_points(frame: _Frame) -> np.ndarray:
    ph = frame.data.get("phase")
    if ph is None:
        return frame.points
    return frame.points[(ph == 0) | (ph == 1)]


def _spacing_of(path: Path, group: str) -> float:
    import json

    with open_h5(path) as f:
        raw = f[group].attrs.get("scene", "{}")
    raw = raw.decode() if isinstance(raw, bytes) else raw
    try:
        sp = json.loads(raw).get("spacing")
    except ValueError:
        sp = None
    if sp:
        return float(sp)
    with open_h5(path) as f:
        h = float(f[group].attrs.get("smoothing_radius_force_m", 0.02))
    return h / 2.0


def _write_surfaces(
    path: Path, group: str, out: Path, frames: list[int], overwrite: bool
) -> list[Path]:
    spacing = _spacing_of(path, group)
    series = out.with_name(out.stem + "_surface")
    series.mkdir(exist_ok=True)
    entries, files = [], []
    for frame, i in zip(_read_frames(path, group, frames), frames, strict=True):
        pts = _surface_points(frame)
        if len(pts) == 0:
            continue
        surf = metaball_surface(pts, spacing)
        name = f"{series.name}/{series.name}_{i:06d}.vtp"
        _write_vtp(surf, out.parent / name, overwrite)
        entries.append((frame.time, name))
        files.append(out.parent / name)
    pvd = out.with_name(out.stem + "_surface.pvd")
    _write_pvd(pvd, entries, overwrite)
    return [pvd, *files]


# --------------------------------------------------------------------------- pvd series


def write_pvd_series(
    out: Path, polys: Iterable[tuple[int, float, Any]], overwrite: bool
) -> tuple[Path, list[Path], list[float]]:
    """Write ``(frame index, time, polydata)`` items as ``.vtp`` files in the folder
    ``out.stem`` beside ``out`` and the ``.pvd`` collection that lists them with their times.

    Returns the ``.pvd`` path, the ``.vtp`` paths and the times (one item at a time in memory).
    """
    out = out if out.suffix == ".pvd" else out.with_suffix(".pvd")
    series = out.with_name(out.stem)
    series.mkdir(exist_ok=True)
    entries, files, times = [], [], []
    for i, time, poly in polys:
        rel = f"{series.name}/{series.name}_{i:06d}.vtp"
        _write_vtp(poly, out.parent / rel, overwrite)
        entries.append((float(time), rel))
        files.append(out.parent / rel)
        times.append(float(time))
    _write_pvd(out, entries, overwrite)
    return out, files, times


# --------------------------------------------------------------------------- particles: pvd


def particles_to_pvd(
    path: Path,
    group: str,
    out: Path,
    frames: list[int],
    *,
    surfaces: bool = False,
    overwrite: bool = False,
) -> ExportResult:
    """``.pvd`` collection + one ``.vtp`` per frame (in the folder ``out.stem``)."""
    polys = (
        (i, frame.time, _polydata(frame.points, frame.data))
        for frame, i in zip(_read_frames(path, group, frames), frames, strict=True)
    )
    out, files, times = write_pvd_series(out, polys, overwrite)
    files.insert(0, out)
    if surfaces:
        files += _write_surfaces(path, group, out, frames, overwrite)
    return ExportResult(files, frames, times)


# --------------------------------------------------------------------------- particles: vtkhdf


def particles_to_vtkhdf(
    path: Path,
    group: str,
    out: Path,
    frames: list[int],
    *,
    surfaces: bool = False,
    overwrite: bool = False,
) -> ExportResult:
    """One VTKHDF 2.0 file of temporal PolyData (vertices written once, replayed)."""
    import h5py

    times = []
    with atomic_file(out, overwrite=overwrite) as tmp, h5py.File(tmp, "w") as h:
        root = h.create_group("VTKHDF")
        root.attrs["Version"] = np.array([2, 0], np.int64)
        typ = "PolyData".encode("ascii")
        root.attrs.create("Type", typ, dtype=h5py.string_dtype("ascii", len(typ)))
        steps = root.create_group("Steps")
        pd = root.create_group("PointData")
        pdo = steps.create_group("PointDataOffsets")
        nsteps = len(frames)
        n = None
        for s, frame in enumerate(_read_frames(path, group, frames)):
            if n is None:
                n = len(frame.points)
                root.create_dataset("Points", (nsteps * n, 3), np.float32, chunks=(n, 3))
                root.create_dataset("NumberOfPoints", data=np.full(nsteps, n, np.int64))
                for topo in ("Vertices", "Lines", "Polygons", "Strips"):
                    t = root.create_group(topo)
                    cells = n if topo == "Vertices" else 0
                    t.create_dataset("NumberOfCells", data=np.full(nsteps, cells, np.int64))
                    t.create_dataset(
                        "NumberOfConnectivityIds", data=np.full(nsteps, cells, np.int64)
                    )
                    t.create_dataset("Offsets", data=np.arange(cells + 1, dtype=np.int64))
                    t.create_dataset("Connectivity", data=np.arange(cells, dtype=np.int64))
                for name, arr in frame.data.items():
                    a = np.asarray(arr)
                    dt = np.int32 if a.dtype == np.int8 else a.dtype
                    shape = (nsteps * n,) + a.shape[1:]
                    pd.create_dataset(name, shape, dt, chunks=(n,) + a.shape[1:])
                    pdo.create_dataset(name, data=np.arange(nsteps, dtype=np.int64) * n)
            root["Points"][s * n : (s + 1) * n] = frame.points
            for name, arr in frame.data.items():
                pd[name][s * n : (s + 1) * n] = arr
            times.append(frame.time)
        steps.attrs["NSteps"] = np.int64(nsteps)
        steps.create_dataset("Values", data=np.asarray(times, np.float64))
        steps.create_dataset("PartOffsets", data=np.zeros(nsteps, np.int64))
        steps.create_dataset("NumberOfParts", data=np.ones(nsteps, np.int64))
        steps.create_dataset("PointOffsets", data=np.arange(nsteps, dtype=np.int64) * n)
        steps.create_dataset("CellOffsets", data=np.zeros((nsteps, 4), np.int64))
        steps.create_dataset("ConnectivityIdOffsets", data=np.zeros((nsteps, 4), np.int64))
    files = [out]
    if surfaces:
        files += _write_surfaces(path, group, out, frames, overwrite)
    return ExportResult(files, frames, times)


# --------------------------------------------------------------------------- particles: xdmf

_XDMF_TYPES = {
    "float32": ("Float", "4"),
    "float64": ("Float", "8"),
    "int8": ("Char", "1"),
    "int32": ("Int", "4"),
    "int64": ("Int", "8"),
}


def _hdf_item(parent: Any, ref: str, shape: tuple[int, ...], dtype: np.dtype) -> Any:
    nt, prec = _XDMF_TYPES[np.dtype(dtype).name]
    item = ET.SubElement(
        parent,
        "DataItem",
        Format="HDF",
        NumberType=nt,
        Precision=prec,
        Dimensions=" ".join(map(str, shape)),
    )
    item.text = ref
    return item


def _slab(parent: Any, ref: str, shape: tuple[int, ...], dtype: np.dtype, frame: int) -> Any:
    """A hyperslab selecting one frame (first axis) of a stored dataset."""
    sub = (1,) + shape[1:]
    out_dims = shape[1:]
    slab = ET.SubElement(
        parent,
        "DataItem",
        ItemType="HyperSlab",
        Dimensions=" ".join(map(str, out_dims)),
        Type="HyperSlab",
    )
    sel = ET.SubElement(
        slab, "DataItem", Dimensions=f"3 {len(shape)}", Format="XML", NumberType="Int"
    )
    start = [frame] + [0] * (len(shape) - 1)
    stride = [1] * len(shape)
    sel.text = " ".join(map(str, start + stride + list(sub)))
    _hdf_item(slab, ref, shape, dtype)
    return slab


def particles_to_xdmf(
    path: Path,
    group: str,
    out: Path,
    frames: list[int],
    *,
    surfaces: bool = False,
    overwrite: bool = False,
) -> ExportResult:
    """An XDMF 2 sidecar pointing into the store's datasets (no data copied)."""
    out = Path(out)
    try:
        store_ref = os.path.relpath(path.resolve(), out.resolve().parent)
    except ValueError:
        store_ref = str(path.resolve())
    with open_h5(path) as f:
        g = f[group]
        n = int(g["position"].shape[1])
        times = g["time"][...]
        infos = {
            name: (tuple(g[name].shape), g[name].dtype)
            for name in ("position",) + PARTICLE_FRAME_VARS + PARTICLE_STATIC_VARS
            if name in g
        }
    gpath = group.rstrip("/")
    root = ET.Element("Xdmf", Version="2.0")
    domain = ET.SubElement(root, "Domain")
    coll = ET.SubElement(
        domain, "Grid", Name="particles", GridType="Collection", CollectionType="Temporal"
    )
    for i in frames:
        grid = ET.SubElement(coll, "Grid", Name=f"frame_{i:06d}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(float(times[i])))
        ET.SubElement(
            grid,
            "Topology",
            TopologyType="Polyvertex",
            NumberOfElements=str(n),
            NodesPerElement="1",
        )
        geo = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
        shape, dt = infos["position"]
        _slab(geo, f"{store_ref}:{gpath}/position", shape, dt, i)
        for name, (shape, dt) in infos.items():
            if name == "position":
                continue
            center = "Node"
            if name in PARTICLE_STATIC_VARS:
                attr = ET.SubElement(
                    grid, "Attribute", Name=name, AttributeType="Scalar", Center=center
                )
                _hdf_item(attr, f"{store_ref}:{gpath}/{name}", shape, dt)
                continue
            atype = "Vector" if len(shape) == 3 else "Scalar"
            attr = ET.SubElement(grid, "Attribute", Name=name, AttributeType=atype, Center=center)
            _slab(attr, f"{store_ref}:{gpath}/{name}", shape, dt, i)
    ET.indent(root)
    with atomic_file(out, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(b'<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n')
            ET.ElementTree(root).write(fh, encoding="utf-8", xml_declaration=False)
    files = [out]
    if surfaces:
        files += _write_surfaces(path, group, out, frames, overwrite)
    return ExportResult(files, frames, [float(times[i]) for i in frames])


register_exporter("particles", "pvd", particles_to_pvd)
register_exporter("particles", "vtkhdf", particles_to_vtkhdf)
register_exporter("particles", "xdmf", particles_to_xdmf)
