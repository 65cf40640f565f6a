"""ParaView exports read back with VTK's own readers: times, counts and values."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.formats import store
from cgstore.formats.errors import FormatError, StoreError
from cgstore.formats.paraview import export_paraview, parse_frames, register_kind
from cgstore.sims.sph.run import run_scene

ARRAYS = ("velocity", "temperature", "density", "phase", "melt_fraction", "mass", "body_id")


def _scene(dim=2, steps=30, every=10):
    hi = [0.1, 0.0 if dim == 2 else 0.06, 0.08]
    return {
        "name": "warm",
        "dim": dim,
        "spacing": 0.01,
        "domain": {"lo": [0, 0, 0], "hi": hi},
        "materials": {"sound_speed": 10.0, "water": {"conductivity": 600.0}},
        "bodies": [
            {
                "name": "ice",
                "phase": "ice",
                "lo": [0.0, 0, 0.0],
                "hi": [0.03, hi[1], 0.03],
                "temperature": -3.0,
            },
            {
                "name": "w",
                "phase": "water",
                "lo": [0.04, 0, 0.0],
                "hi": [0.1, hi[1], 0.05],
                "temperature": 40.0,
            },
        ],
        "solver": {"artificial_viscosity": 0.05, "pressure_clamp": "all"},
        "output": {"steps": steps, "frame_every": every},
    }


@pytest.fixture(scope="module")
def run2d(tmp_path_factory):
    p = tmp_path_factory.mktemp("pv") / "run.h5"
    run_scene(_scene(), p)
    with store.open_dataset(p) as ds:
        ref = ds.load()
    return p, ref


def _np(vtk_array):
    from vtkmodules.util.numpy_support import vtk_to_numpy

    return vtk_to_numpy(vtk_array)


def _check_values(points, get, ref, frame):
    np.testing.assert_array_equal(points, ref["position"].values[frame])
    for name in ARRAYS:
        want = ref[name].values[frame] if "frame" in ref[name].dims else ref[name].values
        np.testing.assert_array_equal(np.asarray(get(name)).reshape(want.shape), want, name)


def test_pvd_series_read_back_by_pyvista_pvd_reader(run2d, tmp_path):
    import pyvista as pv

    path, ref = run2d
    res = export_paraview(path, tmp_path / "out.pvd")
    assert res.frames == [0, 1, 2, 3]
    reader = pv.get_reader(str(tmp_path / "out.pvd"))
    assert isinstance(reader, pv.PVDReader)
    np.testing.assert_array_equal(reader.time_values, ref["time"].values)
    for k, t in enumerate(reader.time_values):
        reader.set_active_time_value(t)
        mesh = reader.read()[0]
        assert mesh.n_points == ref.sizes["particle"] and mesh.n_verts == ref.sizes["particle"]
        _check_values(mesh.points, lambda n, m=mesh: m.point_data[n], ref, k)


def test_vtkhdf_read_back_by_vtkhdfreader(run2d, tmp_path):
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp
    from vtkmodules.vtkIOHDF import vtkHDFReader

    path, ref = run2d
    out = tmp_path / "out.vtkhdf"
    export_paraview(path, out, fmt="vtkhdf")
    import h5py

    with h5py.File(out) as f:  # compressed throughout, exact times
        sizes = []
        f.visititems(
            lambda n, o: sizes.append((n, o.size, o.compression)) if hasattr(o, "ndim") else None
        )
        assert all(c == "gzip" for n, size, c in sizes if size > 64), sizes
        assert f["VTKHDF/Steps/Values"].dtype == np.float64
    r = vtkHDFReader()
    assert r.CanReadFile(str(out))
    r.SetFileName(str(out))
    r.UpdateInformation()
    assert r.GetNumberOfSteps() == ref.sizes["frame"]
    times = r.GetOutputInformation(0).Get(sddp.TIME_STEPS())
    np.testing.assert_array_equal(times, ref["time"].values)
    for k in range(r.GetNumberOfSteps()):
        r.SetStep(k)
        r.Update()
        o = r.GetOutput()
        assert o.GetNumberOfPoints() == ref.sizes["particle"] == o.GetNumberOfVerts()
        pd = o.GetPointData()
        _check_values(_np(o.GetPoints().GetData()), lambda n, pd=pd: _np(pd.GetArray(n)), ref, k)


def test_vtkhdf_every_step_through_pyvista(run2d, tmp_path):
    import pyvista as pv
    from cgstore.formats.paraview import pyvista_vtkhdf_steps

    path, ref = run2d
    out = tmp_path / "out.vtkhdf"
    export_paraview(path, out, fmt="vtkhdf")
    steps = list(pyvista_vtkhdf_steps(out))  # all kept: each mesh is its own copy
    assert not np.array_equal(ref["position"].values[0], ref["position"].values[-1])  # moving
    np.testing.assert_array_equal([t for t, _ in steps], ref["time"].values)
    for k, (_, mesh) in enumerate(steps):
        assert isinstance(mesh, pv.PolyData) and mesh.n_points == ref.sizes["particle"]
        _check_values(mesh.points, lambda n, m=mesh: m.point_data[n], ref, k)
    # the upstream gap the helper covers: pyvista's own reader has no time API and reads step 0
    reader = pv.get_reader(str(out))
    assert not hasattr(reader, "time_values"), "pyvista's HDFReader has time now: use it"
    np.testing.assert_array_equal(reader.read().points, ref["position"].values[0])


def test_xdmf_read_back_by_vtkxdmfreader(run2d, tmp_path):
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader

    src, ref = run2d
    out = tmp_path / "run.xdmf"
    res = export_paraview(src, out, fmt="xdmf", frames="1:4:2")
    assert res.files == [out, tmp_path / "run_frames.h5"]
    assert 'Version="3.0"' in out.read_text() and "HyperSlab" not in out.read_text()

    def read(frame_time):
        r = vtkXdmfReader()
        r.SetFileName(str(out))
        r.UpdateInformation()
        times = r.GetOutputInformation(0).Get(sddp.TIME_STEPS())
        r.UpdateTimeStep(frame_time)
        return times, r.GetOutputDataObject(0)

    times, _ = read(float(ref["time"][1]))
    np.testing.assert_array_equal(times, ref["time"].values[[1, 3]])
    for k in (1, 3):
        _, o = read(float(ref["time"][k]))
        assert o.GetNumberOfPoints() == ref.sizes["particle"] == o.GetNumberOfCells()
        pd = o.GetPointData()
        _check_values(_np(o.GetPoints().GetData()), lambda n, pd=pd: _np(pd.GetArray(n)), ref, k)


def test_surfaces_are_built_for_exported_frames_only(tmp_path):
    import pyvista as pv

    p = tmp_path / "r3.h5"
    run_scene(_scene(dim=3, steps=4, every=2), p)
    res = export_paraview(p, tmp_path / "s.pvd", frames=[0, -1], surfaces=True)
    surf = tmp_path / "s_surface.pvd"
    assert surf in res.files
    reader = pv.get_reader(str(surf))
    assert len(reader.time_values) == 2
    with store.open_dataset(p) as ds:
        pos = ds["position"].values[-1]
        liquid = np.isin(ds["phase"].values[-1], (0, 1))  # ice, water
        assert ds.attrs["particle_spacing_m"] == 0.01
    reader.set_active_time_value(reader.time_values[-1])
    mesh = reader.read()[0]
    assert mesh.n_cells > 100 and mesh.n_points > 100
    lo, hi = pos[liquid].min(0), pos[liquid].max(0)
    assert np.all(mesh.points.min(0) >= lo - 0.03) and np.all(mesh.points.max(0) <= hi + 0.03)
    # the surface encloses the particles: it reaches beyond them on every side
    assert np.all(mesh.points.min(0) < lo) and np.all(mesh.points.max(0) > hi)
    assert len(list((tmp_path / "s_surface").glob("*.vtp"))) == 2


def test_frame_selection_text():
    assert parse_frames("0:10:3", 10) == [0, 3, 6, 9]
    assert parse_frames("2, -1", 5) == [2, 4]
    with pytest.raises(FormatError, match="frame 7 is out of range: the run has 5 frames"):
        parse_frames("7", 5)
    with pytest.raises(FormatError, match="expected indices or slices"):
        parse_frames("a:b", 5)


def test_export_errors(run2d, tmp_path):
    path, _ = run2d
    with pytest.raises(FormatError, match="unknown ParaView format 'vtu'"):
        export_paraview(path, tmp_path / "x.vtu", fmt="vtu")
    export_paraview(path, tmp_path / "x.vtkhdf", fmt="vtkhdf")
    with pytest.raises(StoreError, match="already exists"):
        export_paraview(path, tmp_path / "x.vtkhdf", fmt="vtkhdf")
    export_paraview(path, tmp_path / "x.vtkhdf", fmt="vtkhdf", overwrite=True)
    from cgstore.formats.schemas import btf

    other = tmp_path / "btf.h5"
    ds = btf.from_numpy(np.ones((2, 2, 3, 4, 4), np.float32), [0, 1], [0, 0], [0, 1], [0, 0])
    store.write_datasets(other, {"btf/a": ds})
    with pytest.raises(
        FormatError,
        match=r"a 'btf' dataset cannot be exported for ParaView; the kinds that can are "
        r"gaze, particles \(each to pvd, vtkhdf, xdmf\)",
    ):
        export_paraview(other, tmp_path / "b.pvd")
    with pytest.raises(ValueError, match="registered already"):
        register_kind("particles", lambda *a, **k: iter(()))
