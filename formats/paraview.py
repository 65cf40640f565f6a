"""ParaView/VTK export of stored datasets: ``.pvd`` + ``.vtp`` series, VTKHDF, XDMF 3.

All VTK code of cgstore lives in this module, imported inside the functions
that need it (``import formats`` never loads VTK), and nothing public returns
a raw VTK object (the pyvista rule).

Every exportable kind registers a *frame source* (:func:`register_kind`): a
generator of :class:`Frame` items (points, point data, times) read from the
store; the three writers take any frame source, so every kind exports to every
format:

``pvd``
    One XML PolyData file (``.vtp``, binary, zlib) per frame in ``OUT.stem``/ and
    a ``.pvd`` collection with the times; opens in every ParaView since 3.x
    (including 5.11) and in pyvista's ``PVDReader``. Text point data (marker
    labels) only here.
``vtkhdf``
    One VTKHDF file written by VTK's own ``vtkHDFWriter``: temporal PolyData,
    gzip-compressed (ParaView >= 5.12 / VTK >= 9.3 see every step).
``xdmf``
    XDMF 3 (``OUT.xdmf``) with the frames in a compressed HDF5 companion
    ``OUT.h5`` (:mod:`cgstore.formats.xdmf_export`): plain datasets, no
    hyperslabs, so ParaView's Xdmf3 and legacy XDMF readers, pyvista and meshio's
    ``TimeSeriesReader`` all read it.

``surfaces=True`` adds, for the exported frames only, a Blinn "blobby"
metaball field contoured by VTK (marching cubes) as a second ``.pvd`` series
``OUT.stem_surface.pvd``. What the surface is built from comes from the
schema: the ``phase`` flag table (``flag_values``/``flag_meanings``) and
:data:`cgstore.formats.schemas.particles.SURFACE_PHASES`, at the scale of the
``particle_spacing_m`` attribute.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import FormatError, ParameterError, StoreError, where
from .store import atomic_file, open_h5, resolve_group

if TYPE_CHECKING:
    from vtkmodules.vtkCommonDataModel import vtkPolyData

#: Formats of ``cgstore export paraview``.
EXPORT_FORMATS = ("pvd", "vtkhdf", "xdmf")
#: Output suffix of each format.
SUFFIXES = {"pvd": ".pvd", "vtkhdf": ".vtkhdf", "xdmf": ".xdmf"}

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


@dataclass
class Frame:
    """One exported frame: points [m] (n, 3), point data (n, ...), text point data."""

    index: int
    time: float
    points: np.ndarray
    data: dict[str, np.ndarray]
    labels: dict[str, list[str]] = field(default_factory=dict)


FrameSource = Callable[[Path, str, list[int]], Iterator[Frame]]


@dataclass(frozen=True)
class KindExport:
    """How a kind exports: its frame source, its clock and the variables it needs."""

    frames: FrameSource
    clock: str
    requires: tuple[str, ...]


_KINDS: dict[str, KindExport] = {}
_PLUGINS_LOADED = False


def register_kind(
    kind: str, frames: FrameSource, *, clock: str = "time", requires: Sequence[str] = ()
) -> None:
    """Make ``kind`` exportable in every format.

    Parameters
    ----------
    kind
        Dataset kind (``cgstore_kind``).
    frames
        ``frames(store, group, indices)`` yielding one :class:`Frame` per index.
    clock
        The kind's frame clock variable (its length is the number of frames).
    requires
        Variables a dataset must hold to be exported (checked before writing).

    Kinds other than particles live in modules ``formats/paraview_<name>.py``,
    imported on the first export. Raises ``ValueError`` on a collision (as
    pyvista's reader registry does).
    """
    if kind in _KINDS:
        raise ValueError(f"an exporter for kind {kind!r} is registered already")
    _KINDS[kind] = KindExport(frames, clock, tuple(requires) or (clock,))


def exportable_kinds() -> list[str]:
    """Kinds :func:`export_paraview` can export (each to every format)."""
    _load_plugins()
    return sorted(_KINDS)


def _load_plugins() -> None:
    """Import every ``formats.paraview_*`` module once (they register their kinds)."""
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
    progress: bool = False,
) -> ExportResult:
    """Export a stored dataset for ParaView.

    Parameters
    ----------
    store_path
        cgstore file.
    out
        Output file (``.pvd``, ``.vtkhdf``, ``.xdmf``); series and companion files go beside it.
    fmt
        One of :data:`EXPORT_FORMATS`.
    group
        Dataset group (default: the store's only one).
    frames
        Frames to export (see :func:`parse_frames`), default all.
    surfaces
        Also build metaball surfaces of the exported frames (particle runs).
    overwrite
        Replace existing output files.
    progress
        A progress bar over the frames (stderr, terminals only).

    Examples
    --------
    >>> import tempfile, os
    >>> from cgstore.sims.sph.scenes import dam_break
    >>> from cgstore.sims.sph.run import run_scene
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
    from .extras import require

    require("vtkmodules.vtkCommonCore", "ParaView export")
    store_path = Path(store_path)
    group = resolve_group(store_path, group)
    _load_plugins()
    with open_h5(store_path) as f:
        g = f[group]
        kind = g.attrs.get("cgstore_kind")
        kind = kind.decode() if isinstance(kind, bytes) else str(kind)
        spec = _KINDS.get(kind)
        if spec is None:
            raise FormatError(
                f"{where(store_path, group)}: a {kind!r} dataset cannot be exported for "
                f"ParaView; the kinds that can are {', '.join(sorted(_KINDS))} "
                f"(each to {', '.join(EXPORT_FORMATS)})"
            )
        missing = [v for v in spec.requires if v not in g]
        if missing:
            raise StoreError(
                f"{where(store_path, group)}: a {kind} dataset needs "
                f"{' and '.join(spec.requires)} to be exported for ParaView "
                f"(missing: {', '.join(missing)})"
            )
        n_frames = int(g[spec.clock].shape[0])
    if surfaces and kind != "particles":
        raise ParameterError(f"{where(store_path, group)}: --surfaces exists for particle runs")
    idx = parse_frames(frames, n_frames)
    if not idx:
        raise FormatError(f"{where(store_path, group)}: no frames selected to export")
    from .progress import progress_bar

    out = Path(out)
    with progress_bar(len(idx), f"export {fmt}", enabled=progress, unit="frame") as bar:
        stream = _counted(spec.frames(store_path, group, idx), bar)
        if fmt == "pvd":
            files = _frames_to_pvd(stream, out, overwrite)
        elif fmt == "vtkhdf":
            times = _times(store_path, group, spec, idx)
            files = [_frames_to_vtkhdf(stream, out, overwrite, times)]
        else:
            from .xdmf_export import frames_to_xdmf

            files = frames_to_xdmf(stream, out, overwrite=overwrite)
    if surfaces:
        files += _write_surfaces(store_path, group, out, idx, overwrite)
    return ExportResult(files, idx, _times(store_path, group, spec, idx))


def _counted(frames: Iterator[Frame], bar: Any) -> Iterator[Frame]:
    for frame in frames:
        yield frame
        bar.update(1)


def _times(path: Path, group: str, spec: KindExport, frames: list[int]) -> list[float]:
    with open_h5(path) as f:
        clock = f[group][spec.clock][...]
    return [float(clock[i]) for i in frames]


# --------------------------------------------------------------------------- particles


def particle_frames(path: Path, group: str, frames: list[int]) -> Iterator[Frame]:
    """Frames of a particle run, one at a time (bounded memory)."""
    with open_h5(path) as f:
        g = f[group]
        static = {n: g[n][...] for n in PARTICLE_STATIC_VARS if n in g}
        times = g["time"][...]
        for i in frames:
            data = {n: g[n][i] for n in PARTICLE_FRAME_VARS if n in g}
            data.update(static)
            points = np.asarray(g["position"][i], np.float32)
            yield Frame(i, float(times[i]), points, data)


# --------------------------------------------------------------------------- VTK objects


def _polydata(
    points: np.ndarray, data: dict[str, np.ndarray], labels: dict[str, list[str]] | None = None
) -> vtkPolyData:
    """Vertex PolyData of ``points`` (n, 3) with point data (and text point data ``labels``)."""
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints, vtkStringArray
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
    for name, values in (labels or {}).items():
        text = vtkStringArray()
        text.SetName(name)
        for value in values:
            text.InsertNextValue(value)
        poly.GetPointData().AddArray(text)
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
) -> vtkPolyData:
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


def _surface_of(path: Path, group: str) -> tuple[float, np.ndarray]:
    """Spacing [m] and phase codes of the surface, from schema-declared attributes."""
    from .schemas.particles import SURFACE_PHASES

    with open_h5(path) as f:
        g = f[group]
        spacing = g.attrs.get("particle_spacing_m")
        if spacing is None:
            spacing = float(g.attrs.get("smoothing_radius_force_m", 0.02)) / 2.0
        codes = np.zeros(0, np.int64)
        if "phase" in g:
            meanings = g["phase"].attrs.get("flag_meanings", "")
            meanings = meanings.decode() if isinstance(meanings, bytes) else str(meanings)
            values = np.ravel(g["phase"].attrs.get("flag_values", []))
            table = dict(zip(meanings.split(), values.tolist(), strict=False))
            codes = np.array([table[p] for p in SURFACE_PHASES if p in table], np.int64)
    return float(np.ravel(spacing)[0]), codes


def _write_surfaces(
    path: Path, group: str, out: Path, frames: list[int], overwrite: bool
) -> list[Path]:
    spacing, codes = _surface_of(path, group)
    series = out.with_name(out.stem + "_surface")
    series.mkdir(exist_ok=True)
    entries, files = [], []
    for frame in particle_frames(path, group, frames):
        phase = frame.data.get("phase")
        pts = frame.points if phase is None else frame.points[np.isin(phase, codes)]
        if len(pts) == 0:
            continue
        surf = metaball_surface(pts, spacing)
        name = f"{series.name}/{series.name}_{frame.index:06d}.vtp"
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


# --------------------------------------------------------------------------- the writers


def _frames_to_pvd(frames: Iterable[Frame], out: Path, overwrite: bool) -> list[Path]:
    polys = ((fr.index, fr.time, _polydata(fr.points, fr.data, fr.labels)) for fr in frames)
    pvd, files, _ = write_pvd_series(out, polys, overwrite)
    return [pvd, *files]


def _frames_to_vtkhdf(
    frames: Iterable[Frame], out: Path, overwrite: bool, times: list[float]
) -> Path:
    """Temporal PolyData written by VTK's ``vtkHDFWriter`` (gzip level 4)."""
    from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
    from vtkmodules.vtkCommonDataModel import vtkPolyData
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp
    from vtkmodules.vtkIOHDF import vtkHDFWriter

    stream = iter(frames)

    class _Steps(VTKPythonAlgorithmBase):  # a temporal source: one frame per time step
        def __init__(self) -> None:
            super().__init__(nInputPorts=0, nOutputPorts=1, outputType="vtkPolyData")
            self.current: tuple[int, Any] = (-1, None)

        def RequestInformation(self, request: Any, in_info: Any, out_info: Any) -> int:
            info = out_info.GetInformationObject(0)
            info.Set(sddp.TIME_STEPS(), times, len(times))
            info.Set(sddp.TIME_RANGE(), [times[0], times[-1]], 2)
            return 1

        def RequestData(self, request: Any, in_info: Any, out_info: Any) -> int:
            info = out_info.GetInformationObject(0)
            t = info.Get(sddp.UPDATE_TIME_STEP()) if info.Has(sddp.UPDATE_TIME_STEP()) else 0.0
            k = int(np.argmin(np.abs(np.asarray(times) - t)))
            if k == self.current[0] + 1:  # the writer asks for the steps in order
                fr = next(stream)
                # text arrays stay in the pvd export (vtkHDFWriter cannot store them)
                self.current = (k, _polydata(fr.points, fr.data))
            elif k != self.current[0]:
                raise StoreError(f"{out}: VTK asked for step {k} out of order")
            vtkPolyData.GetData(out_info).ShallowCopy(self.current[1])
            return 1

    with atomic_file(out, overwrite=overwrite) as tmp:
        raw = tmp.with_name(tmp.name + ".vtk")
        try:
            source = _Steps()
            w = vtkHDFWriter()
            w.SetInputConnection(source.GetOutputPort())
            w.SetFileName(str(raw))
            w.SetCompressionLevel(4)
            w.SetWriteAllTimeSteps(True)
            if w.Write() != 1 or not raw.exists():
                raise StoreError(f"{out}: VTK could not write the file")
            _repack_vtkhdf(raw, tmp, times)
        finally:
            raw.unlink(missing_ok=True)
    return out


def pyvista_vtkhdf_steps(path: str | os.PathLike) -> Iterator[tuple[float, Any]]:
    """Every time step of a ``.vtkhdf`` file as ``(time, pyvista mesh)``, read through pyvista.

    pyvista (0.49) opens ``.vtkhdf`` with its ``HDFReader``, which has no time
    API: ``pv.get_reader(path).read()`` returns the first step only (upstream:
    pyvista issue #7089, temporal VTKHDF). The ``vtkHDFReader`` it wraps,
    ``reader.reader``, sees every step; this drives it as a pyvista user can:
    ``UpdateInformation()``, the ``TIME_STEPS`` of its output information,
    ``UpdateTimeStep(t)`` and ``pv.wrap`` of the output (copied, so the meshes
    stay valid after the next step). Needs pyvista, which cgstore itself
    does not install; ``.pvd`` and ``.xdmf`` exports need no helper (pyvista's
    ``PVDReader`` and ``XdmfReader`` have ``time_values``).

    Examples
    --------
    >>> from cgstore.formats import store
    >>> from cgstore.formats.samples import sample_particles
    >>> import tempfile, pathlib
    >>> tmp = pathlib.Path(tempfile.mkdtemp())
    >>> _ = store.write_dataset(tmp / "run.h5", "particles/run", sample_particles(n_frames=3))
    >>> _ = export_paraview(tmp / "run.h5", tmp / "run.vtkhdf", fmt="vtkhdf")
    >>> [(round(t, 2), mesh.n_points) for t, mesh in pyvista_vtkhdf_steps(tmp / "run.vtkhdf")]
    [(0.0, 512), (0.05, 512), (0.1, 512)]
    """
    import pyvista as pv
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp

    vtk_reader = pv.get_reader(str(path)).reader  # the vtkHDFReader behind pyvista's HDFReader
    vtk_reader.UpdateInformation()
    times = vtk_reader.GetOutputInformation(0).Get(sddp.TIME_STEPS()) or (0.0,)
    for t in times:
        vtk_reader.UpdateTimeStep(t)
        yield float(t), pv.wrap(vtk_reader.GetOutputDataObject(0)).copy(deep=True)


def _repack_vtkhdf(src: Path, dst: Path, times: list[float], rows: int = 1 << 20) -> None:
    """Copy ``src`` compressed throughout, with the exact float64 times.

    ``vtkHDFWriter`` leaves its offset arrays uncompressed in 25000-element
    chunks (200 kB for an 11-element array) and stores the times as float32.
    """
    import h5py

    gzip = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        b.attrs.update(a.attrs)

        def copy(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Group):
                b.require_group(name).attrs.update(obj.attrs)
                return
            if name == "VTKHDF/Steps/Values":
                b.create_dataset(name, data=np.asarray(times, np.float64))
                return
            big = obj.size > 64
            chunks = (min(obj.shape[0], 65536), *obj.shape[1:]) if big and obj.ndim else None
            d = b.create_dataset(name, obj.shape, obj.dtype, chunks=chunks, **(gzip if big else {}))
            for start in range(0, obj.shape[0] if obj.ndim else 0, rows):
                d[start : start + rows] = obj[start : start + rows]
            if not obj.ndim:
                d[()] = obj[()]
            d.attrs.update(obj.attrs)

        a.visititems(copy)


register_kind("particles", particle_frames, clock="time", requires=("time", "position"))
