"""The interop matrix (tests/interop/matrix.py): what each foreign reader makes of each file
cgstore writes, and the README table generated from it."""

from __future__ import annotations

import pytest
from matrix import (
    EXPORT_READERS,
    KINDS,
    NO_VTKHDF,
    NOT_INSTALLED,
    PYVISTA_VTKHDF,
    STORE_READERS,
    build_matrix,
    merge_absent,
    readme_table,
    render_table,
)


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    return build_matrix(tmp_path_factory.mktemp("matrix"))


def test_every_store_kind_opens_in_every_installed_reader(matrix):
    for kind in KINDS:
        for reader in STORE_READERS:
            cell = matrix[f"store: {kind}"][reader]
            if cell.note == NOT_INSTALLED:
                continue
            assert cell.opens, (kind, reader, cell)
    # netCDF-C and h5py see the same variables; the time steps agree everywhere
    for row in ("store: particles", "store: particles, SWMR stream", "store: gaze"):
        cells = matrix[row]
        assert cells["h5py"].arrays == cells["netCDF4 (netCDF-C)"].arrays
        steps = {cells[r].steps for r in ("h5py", "xarray h5netcdf", "netCDF4 (netCDF-C)")}
        assert len(steps) == 1 and None not in steps
    assert matrix["store: particles, SWMR stream"]["h5py"].steps == 4  # 2 written + 2 appended


def test_every_export_opens_with_every_step(matrix):
    for writer, cells in matrix.items():
        if not writer.startswith("export"):
            continue
        fmt = writer.split()[1]
        vtk, pv = cells["VTK"], cells["pyvista"]
        assert vtk.opens and pv.opens, writer
        assert vtk.arrays == pv.arrays and pv.steps == vtk.steps, writer
        if fmt == "vtkhdf":  # pyvista's HDFReader has no time API: its vtkHDFReader is driven
            assert pv.note == PYVISTA_VTKHDF, writer
        if fmt == "xdmf":
            assert cells["meshio"].opens and cells["meshio"].steps == vtk.steps, writer
        if fmt == "vtkhdf":
            assert cells["h5py"].steps == vtk.steps and "compressed" in cells["h5py"].note
    assert matrix["export vtkhdf (particles)"]["VTK"].steps == 6
    assert matrix["export xdmf (gaze)"]["VTK"].steps == 3
    assert set(EXPORT_READERS) == set(matrix["export pvd (gaze)"])


def test_readme_table_is_the_generated_one(matrix):
    recorded = readme_table()
    generated = merge_absent(render_table(matrix), recorded)
    assert generated == recorded, (
        "README's interop table is stale: run `python tests/interop/matrix.py --write-readme`"
    )


@pytest.mark.parametrize("reader", ["ParaView pvbatch", "VTK Xdmf3"])
def test_paraview_own_readers_open_every_export(matrix, reader):
    cells = {w: c[reader] for w, c in matrix.items() if w.startswith("export")}
    if any(c.note == NOT_INSTALLED for c in cells.values()):
        pytest.skip(
            f"{reader} is not installed here (ParaView's pvbatch; the vtk wheels on PyPI "
            "do not build vtkXdmf3Reader)"
        )
    for writer, cell in cells.items():
        if reader == "VTK Xdmf3" and "xdmf" not in writer:
            continue
        if cell.note == NO_VTKHDF:  # ParaView 5.11 (Debian 12): VTKHDF needs >= 5.12
            assert "vtkhdf" in writer
            continue
        assert cell.opens and cell.steps == matrix[writer]["VTK"].steps, (writer, cell)
