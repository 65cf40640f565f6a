"""The interop matrix: every file cgstore writes against every reader that installs from the
package index (plus ``ncdump``/``h5dump``/``pvbatch`` where present).

:func:`build_matrix` writes the files into a folder and runs each reader on each;
:func:`render_table` makes the README table of it. ``python tests/interop/matrix.py``
prints the table, ``--write-readme`` puts it into README.md between the markers;
``tests/interop/test_matrix.py`` checks the README against a fresh run.

A cell says whether the file opens and, where the reader tells, how many arrays
(data variables, or point-data arrays) and time steps it sees. netCDF-C readers
(netCDF4-python, ``ncdump``) run in child processes: a crash is a ``no (exit -11)``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
README = ROOT / "README.md"
START, END = "<!-- interop-table:start -->", "<!-- interop-table:end -->"
PIG = ROOT.parent / "shared" / "data" / "mocap" / "PiG_Motion-FlatFoot-Full.c3d"

#: Store kinds in the sample store, and the dimension whose length counts as time steps.
KINDS = {
    "btf": None,
    "btf_factors": None,
    "btf_basis": None,
    "particles": "frame",
    "gaze": "time_mocap",
    "descriptors": None,
}
STORE_READERS = (
    "h5py",
    "xarray h5netcdf",
    "xarray cgstore",
    "netCDF4 (netCDF-C)",
    "ncdump",
    "h5dump",
)
EXPORT_READERS = ("VTK", "VTK Xdmf3", "pyvista", "meshio", "h5py", "ParaView pvbatch")
NOT_INSTALLED = "not installed here"


@dataclass(frozen=True)
class Cell:
    """What a reader made of a file."""

    opens: bool
    arrays: int | None = None
    steps: int | None = None
    note: str = ""

    def text(self) -> str:
        if self.note == NOT_INSTALLED:
            return NOT_INSTALLED
        if not self.opens:
            return f"no ({self.note})" if self.note else "no"
        bits = []
        if self.arrays is not None:
            bits.append(f"{self.arrays} arrays")
        if self.steps is not None:
            bits.append(f"{self.steps} steps")
        if self.note:
            bits.append(self.note)
        return "yes" + (": " + ", ".join(bits) if bits else "")


def _run(argv: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


# --------------------------------------------------------------------------- store readers


def _steps_of(sizes: dict, kind: str) -> int | None:
    dim = KINDS[kind]
    return None if dim is None else int(sizes[dim])


def read_h5py(path: Path, group: str, kind: str) -> Cell:
    import h5py

    with h5py.File(path, "r") as f:
        g = f[group]
        names = [n for n, d in g.items() if isinstance(d, h5py.Dataset)]
        scales = {n for n in names if g[n].attrs.get("CLASS") == b"DIMENSION_SCALE"}
        sizes = {n: g[n].shape[0] for n in scales if g[n].ndim}
        return Cell(True, len([n for n in names if n not in scales]), _steps_of(sizes, kind))


def read_xarray(engine: str) -> Callable[[Path, str, str], Cell]:
    def read(path: Path, group: str, kind: str) -> Cell:
        import xarray as xr

        with xr.open_dataset(path, group=group, engine=engine) as ds:
            ds.load()
            steps = (
                _steps_of(dict(ds.sizes), kind)
                if engine == "h5netcdf" or kind != "btf_factors"
                else None
            )
            return Cell(True, len(ds.data_vars), steps)

    return read


_NETCDF4 = r"""
import json, sys
import netCDF4
with netCDF4.Dataset(sys.argv[1]) as nc:
    g = nc[sys.argv[2].strip("/")]
    names = [v for v in g.variables if v not in g.dimensions]
    for v in names:
        g[v][...]
    print(json.dumps({"arrays": len(names), "sizes": {k: len(d) for k, d in g.dimensions.items()}}))
"""


def read_netcdf4(path: Path, group: str, kind: str) -> Cell:
    proc = _run([sys.executable, "-c", _NETCDF4, str(path), group])
    if proc.returncode:
        return Cell(False, note=f"exit {proc.returncode}")
    out = json.loads(proc.stdout)
    return Cell(True, out["arrays"], _steps_of(out["sizes"], kind))


def read_ncdump(path: Path, group: str, kind: str) -> Cell:
    if shutil.which("ncdump") is None:
        return Cell(False, note=NOT_INSTALLED)
    proc = _run(["ncdump", "-h", str(path)])
    leaf = group.rsplit("/", 1)[-1]
    ok = proc.returncode == 0 and f"group: {leaf} {{" in proc.stdout
    return Cell(ok, note="" if ok else f"exit {proc.returncode}")


def read_h5dump(path: Path, group: str, kind: str) -> Cell:
    if shutil.which("h5dump") is None:
        return Cell(False, note=NOT_INSTALLED)
    proc = _run(["h5dump", "-H", "-g", group, str(path)])
    ok = proc.returncode == 0 and "DATASET" in proc.stdout
    return Cell(ok, note="" if ok else f"exit {proc.returncode}")


STORE_READER_FNS = {
    "h5py": read_h5py,
    "xarray h5netcdf": read_xarray("h5netcdf"),
    "xarray cgstore": read_xarray("cgstore"),
    "netCDF4 (netCDF-C)": read_netcdf4,
    "ncdump": read_ncdump,
    "h5dump": read_h5dump,
}


# --------------------------------------------------------------------------- export readers


def _vtk_arrays(data_object) -> int:
    pd = data_object.GetPointData()
    return sum(1 for i in range(pd.GetNumberOfArrays()) if pd.GetArrayName(i) != "position")


def read_vtk(path: Path, fmt: str) -> Cell:
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp

    if fmt == "pvd":
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

        entries = ET.parse(path).getroot().iter("DataSet")
        files = [path.parent / e.get("file") for e in entries]
        r = vtkXMLPolyDataReader()
        r.SetFileName(str(files[0]))
        r.Update()
        ok = r.GetOutput().GetNumberOfPoints() > 0
        return Cell(ok, _vtk_arrays(r.GetOutput()), len(files), "vtkXMLPolyDataReader")
    if fmt == "vtkhdf":
        from vtkmodules.vtkIOHDF import vtkHDFReader

        r = vtkHDFReader()
        r.SetFileName(str(path))
        r.Update()
        return Cell(
            r.GetOutput().GetNumberOfPoints() > 0,
            _vtk_arrays(r.GetOutput()),
            r.GetNumberOfSteps(),
            "vtkHDFReader",
        )
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader

    r = vtkXdmfReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(sddp.TIME_STEPS()) or ()
    r.UpdateTimeStep(times[0])
    out = r.GetOutputDataObject(0)
    return Cell(out.GetNumberOfPoints() > 0, _vtk_arrays(out), len(times), "vtkXdmfReader")


def read_vtk_xdmf3(path: Path, fmt: str) -> Cell:
    """ParaView's default XDMF reader; the vtk wheels on PyPI do not build it."""
    if fmt != "xdmf":
        return Cell(False, note="not XDMF")
    try:
        from vtkmodules.vtkIOXdmf3 import vtkXdmf3Reader
    except ImportError:
        return Cell(False, note=NOT_INSTALLED)
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp

    r = vtkXdmf3Reader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(sddp.TIME_STEPS()) or ()
    r.UpdateTimeStep(times[0])
    out = r.GetOutputDataObject(0)
    return Cell(out.GetNumberOfPoints() > 0, _vtk_arrays(out), len(times))


#: pyvista 0.49's HDFReader has no time API; its wrapped vtkHDFReader is driven instead.
PYVISTA_VTKHDF = "through reader.reader (HDFReader has no time API)"


def read_pyvista(path: Path, fmt: str) -> Cell:
    import pyvista as pv

    reader = pv.get_reader(str(path))
    mesh = reader.read()
    if isinstance(mesh, pv.MultiBlock):
        mesh = mesh[0]
    names = [n for n in mesh.point_data if n != "position"]
    if hasattr(reader, "time_values"):
        return Cell(mesh.n_points > 0, len(names), len(reader.time_values))
    from cgstore.formats.paraview import pyvista_vtkhdf_steps

    steps = list(pyvista_vtkhdf_steps(path))  # README: the calls a pyvista user makes
    opens = all(m.n_points > 0 for _, m in steps)
    return Cell(mesh.n_points > 0 and opens, len(names), len(steps), PYVISTA_VTKHDF)


def read_meshio(path: Path, fmt: str) -> Cell:
    import meshio

    if fmt != "xdmf":
        return Cell(False, note=f"meshio has no {fmt} reader")
    with meshio.xdmf.TimeSeriesReader(str(path)) as r:
        points, _ = r.read_points_cells()
        _, point_data, _ = r.read_data(0)
        names = [n for n in point_data if n != "position"]
        return Cell(len(points) > 0, len(names), r.num_steps, "TimeSeriesReader")


def read_export_h5py(path: Path, fmt: str) -> Cell:
    import h5py

    if fmt == "pvd":
        return Cell(False, note="not HDF5")
    target = path if fmt == "vtkhdf" else path.with_name(path.stem + "_frames.h5")
    with h5py.File(target, "r") as f:
        if fmt == "vtkhdf":
            steps = int(f["VTKHDF/Steps"].attrs["NSteps"])
            return Cell(
                True,
                len(f["VTKHDF/PointData"]),
                steps,
                "compressed" if f["VTKHDF/Points"].compression else "",
            )
        return Cell(True, None, len(f), f"{target.name}")


_PVBATCH = r"""
import sys
from paraview.simple import OpenDataFile
r = OpenDataFile(sys.argv[1])
if r is None:
    sys.exit("no reader")
t = r.TimestepValues
t = list(t) if hasattr(t, "__len__") else ([] if t is None else [t])
r.UpdatePipeline(t[0] if t else 0.0)  # without a time, Xdmf3ReaderS reports 0 points
print(type(r).__name__, len(t), r.GetDataInformation().GetNumberOfPoints())
"""

#: ParaView reads VTKHDF point-cloud time series from 5.12 on (README: "vtkhdf needs >= 5.12").
NO_VTKHDF = "ParaView < 5.12 has no VTKHDF reader"


def _pvbatch_version(exe: str) -> tuple[int, ...]:
    proc = _run([exe, "--version"], timeout=60)
    words = (proc.stdout + proc.stderr).split()
    numbers = [w for w in words if w[:1].isdigit() and "." in w]
    return tuple(int(v) for v in numbers[0].split(".")[:2]) if numbers else (0,)


def read_pvbatch(path: Path, fmt: str) -> Cell:
    exe = shutil.which("pvbatch")
    if exe is None:
        return Cell(False, note=NOT_INSTALLED)
    if fmt == "vtkhdf" and _pvbatch_version(exe) < (5, 12):
        return Cell(False, note=NO_VTKHDF)
    script = path.with_name("pvbatch_probe.py")
    script.write_text(_PVBATCH)
    proc = _run([exe, str(script), str(path)], timeout=300)
    if proc.returncode:
        return Cell(False, note=f"exit {proc.returncode}")
    name, steps, points = proc.stdout.split()[-3:]
    return Cell(int(points) > 0, None, int(steps), name)  # the reader ParaView picked


EXPORT_READER_FNS = {
    "VTK": read_vtk,
    "VTK Xdmf3": read_vtk_xdmf3,
    "pyvista": read_pyvista,
    "meshio": read_meshio,
    "h5py": read_export_h5py,
    "ParaView pvbatch": read_pvbatch,
}


# --------------------------------------------------------------------------- the matrix


def write_swmr(folder: Path) -> Path:
    """A particle store streamed by a SWMR writer (two frames appended in SWMR mode)."""
    from cgstore.formats import swmr
    from cgstore.formats.samples import sample_particles

    ds = sample_particles(n_frames=2)
    path = folder / "swmr.h5"
    with swmr.create(path, overwrite=True) as st:
        st.write_dataset("particles/falling_cube", ds, chunks={"frame": 1})
    writer = swmr.SwmrAppender(path, "/particles/falling_cube")
    try:
        for k in (2, 3):
            frame = {n: ds[n].values[-1:] for n in ds.variables if ds[n].dims[:1] == ("frame",)}
            frame["time"] = np.array([float(k)])
            writer.append(frame)
    finally:
        writer.close()
    return path


def write_files(folder: Path) -> tuple[Path, dict[str, tuple[Path, str]]]:
    """The sample store (every kind) and the ParaView exports; returns store, exports."""
    from cgstore.formats import registry, store
    from cgstore.formats.paraview import export_paraview
    from cgstore.formats.samples import sample_store_datasets

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "sample.h5"
    store.write_datasets(path, sample_store_datasets(seed=0), if_exists="replace_file")
    exports: dict[str, tuple[Path, str]] = {}
    for fmt, suffix in (("pvd", ".pvd"), ("vtkhdf", ".vtkhdf"), ("xdmf", ".xdmf")):
        out = folder / f"particles{suffix}"
        export_paraview(path, out, fmt=fmt, group="particles/falling_cube", overwrite=True)
        exports[f"export {fmt} (particles)"] = (out, fmt)
    ((group, trial),) = registry.read(PIG).items()
    trial_store = folder / "trial.h5"
    store.write_datasets(trial_store, {group: trial}, if_exists="replace_file")
    for fmt, suffix in (("pvd", ".pvd"), ("vtkhdf", ".vtkhdf"), ("xdmf", ".xdmf")):
        out = folder / f"gaze{suffix}"
        export_paraview(trial_store, out, fmt=fmt, frames="30:60:10", overwrite=True)
        exports[f"export {fmt} (gaze)"] = (out, fmt)
    return path, exports


def _safe(fn: Callable[..., Cell], *args) -> Cell:
    try:
        return fn(*args)
    except Exception as exc:  # a reader's failure is a result, not a crash of the matrix
        return Cell(False, note=f"{type(exc).__name__}")


def build_matrix(folder: Path) -> dict[str, dict[str, Cell]]:
    """``{writer: {reader: Cell}}`` for every file cgstore writes (see module docs)."""
    path, exports = write_files(folder)
    rows: dict[str, dict[str, Cell]] = {}
    for kind in KINDS:
        group = f"/{kind}/" + {"particles": "falling_cube", "gaze": "synthetic_walk"}.get(
            kind, "sample"
        )
        rows[f"store: {kind}"] = {
            r: _safe(fn, path, group, kind) for r, fn in STORE_READER_FNS.items()
        }
    swmr_path = write_swmr(folder)
    rows["store: particles, SWMR stream"] = {
        r: _safe(fn, swmr_path, "/particles/falling_cube", "particles")
        for r, fn in STORE_READER_FNS.items()
    }
    for label, (out, fmt) in exports.items():
        rows[label] = {r: _safe(fn, out, fmt) for r, fn in EXPORT_READER_FNS.items()}
    return rows


def render_table(rows: dict[str, dict[str, Cell]]) -> str:
    """The markdown tables (stores, exports) of :func:`build_matrix`."""
    out = []
    for readers, prefix in ((STORE_READERS, "store"), (EXPORT_READERS, "export")):
        out.append("| written by cgstore | " + " | ".join(readers) + " |")
        out.append("|---" * (len(readers) + 1) + "|")
        for writer, cells in rows.items():
            if writer.startswith(prefix):
                out.append(f"| {writer} | " + " | ".join(cells[r].text() for r in readers) + " |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def readme_table(text: str | None = None) -> str:
    """The table between the README markers."""
    text = README.read_text(encoding="utf-8") if text is None else text
    if START not in text or END not in text:
        raise SystemExit(f"{README}: no {START} ... {END} block")
    return text.split(START, 1)[1].split(END, 1)[0].strip("\n") + "\n"


def merge_absent(generated: str, recorded: str) -> str:
    """``generated`` with the cells of readers not installed here taken from ``recorded``."""
    gen, rec = generated.splitlines(), recorded.splitlines()
    if len(gen) != len(rec):
        return generated
    merged = []
    for g, r in zip(gen, rec, strict=True):
        gc, rc = g.split(" | "), r.split(" | ")
        if len(gc) == len(rc):
            g = " | ".join(rc[i] if NOT_INSTALLED in c else c for i, c in enumerate(gc))
        merged.append(g)
    return "\n".join(merged) + "\n"


def main(argv: list[str]) -> int:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        table = render_table(build_matrix(Path(tmp)))
    if "--write-readme" in argv:
        table = merge_absent(table, readme_table())  # keep the cells of readers absent here
        text = README.read_text(encoding="utf-8")
        head, _, rest = text.partition(START)
        _, _, tail = rest.partition(END)
        README.write_text(f"{head}{START}\n{table}{END}{tail}", encoding="utf-8")
    else:
        sys.stdout.write(table)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
