"""XDMF 3 export of point-cloud time series: an ``.xdmf`` file and its HDF5 companion.

The frames go into ``OUT_frames.h5`` beside ``OUT.xdmf`` (gzip-compressed, one group
per step: ``/step_000000/points``, ``/step_000000/vertices``, one dataset per
point-data array), and the XML lists them as a temporal collection of
``Polyvertex`` grids. Only plain whole-dataset ``DataItem``\\ s are used (no
hyperslabs into the store, no ``xi:include``), the subset every XDMF reader
agrees on: ParaView's Xdmf3 reader (its default since 5.x) and its legacy
XDMF reader, VTK's ``vtkXdmfReader`` (what pyvista wraps) and meshio's
``TimeSeriesReader``. meshio takes the points of the first step only, so each
step also carries its points as the point-data vector ``position``.

Written with h5py and XML only; the frames come from the ParaView export's
frame sources (:mod:`cgstore.formats.paraview`).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .store import atomic_file

#: numpy dtype -> (XDMF NumberType, Precision).
XDMF_TYPES = {
    "float32": ("Float", "4"),
    "float64": ("Float", "8"),
    "int32": ("Int", "4"),
    "int64": ("Int", "8"),
    "uint8": ("UChar", "1"),
}


def _data_item(parent: Any, ref: str, array: np.ndarray) -> None:
    number, precision = XDMF_TYPES[array.dtype.name]
    item = ET.SubElement(
        parent,
        "DataItem",
        Format="HDF",
        NumberType=number,
        Precision=precision,
        Dimensions=" ".join(map(str, array.shape)),
    )
    item.text = ref


def _portable(array: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(array)
    if a.dtype.kind == "b" or a.dtype == np.int8 or a.dtype == np.int16:
        return a.astype(np.int32)
    if a.dtype == np.float16:
        return a.astype(np.float32)
    if a.dtype.name not in XDMF_TYPES:
        return a.astype(np.float64 if a.dtype.kind == "f" else np.int64)
    return a


def frames_to_xdmf(frames: Iterable[Any], out: Path, *, overwrite: bool = False) -> list[Path]:
    """Write ``frames`` (:class:`cgstore.formats.paraview.Frame`) as ``out`` (.xdmf) + ``.h5``.

    Returns the two paths. Text point data (``Frame.labels``) is left out.
    """
    import h5py

    out = Path(out)
    companion = out.with_name(out.stem + "_frames.h5")  # never the store itself
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    coll = ET.SubElement(
        domain, "Grid", Name="frames", GridType="Collection", CollectionType="Temporal"
    )
    ref_name = os.path.basename(companion)
    opts = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    with atomic_file(companion, overwrite=overwrite) as tmp, h5py.File(tmp, "w") as h5:
        for fr in frames:
            name = f"step_{fr.index:06d}"
            g = h5.create_group(name)
            points = np.ascontiguousarray(fr.points, np.float32)
            n = len(points)
            vertices = np.arange(n, dtype=np.int64).reshape(n, 1)
            arrays = {"points": points, "vertices": vertices, "position": points}
            arrays.update({k: _portable(v) for k, v in fr.data.items()})
            for key, arr in arrays.items():
                if key != "position":
                    g.create_dataset(key, data=arr, **(opts if arr.size > 1 else {}))
            grid = ET.SubElement(coll, "Grid", Name=name, GridType="Uniform")
            ET.SubElement(grid, "Time", Value=repr(float(fr.time)))
            topo = ET.SubElement(
                grid,
                "Topology",
                TopologyType="Polyvertex",
                NumberOfElements=str(n),
                NodesPerElement="1",
            )
            _data_item(topo, f"{ref_name}:/{name}/vertices", vertices)
            geo = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
            _data_item(geo, f"{ref_name}:/{name}/points", points)
            for key, arr in arrays.items():
                if key in ("points", "vertices"):
                    continue
                path = "points" if key == "position" else key
                kind = (
                    "Scalar" if arr.ndim == 1 else "Vector" if arr.shape[1:] == (3,) else "Matrix"
                )
                attr = ET.SubElement(grid, "Attribute", Name=key, AttributeType=kind, Center="Node")
                _data_item(attr, f"{ref_name}:/{name}/{path}", arr)
    ET.indent(root)
    with atomic_file(out, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(b'<?xml version="1.0" ?>\n')
            ET.ElementTree(root).write(fh, encoding="utf-8", xml_declaration=False)
    return [out, companion]
