"""Optional dependencies: which ``pip install 'cgstore[EXTRA]'`` provides a module.

The core install (``pip install cgstore``) holds the store, the xarray
engine, the schemas and the command line. The science stacks are extras:

=============  =============================================================
``[btf]``      BTF image readers (OpenCV, OpenEXR), previews, texture synthesis
``[sph]``      SPH ice melting: voxelized meshes (meshio), plots
``[gaze]``     motion capture and eye readers (ezc3d, c3d, bvhio), plots
``[retrieval]``  saliency and descriptors (OpenCV, Pillow), plots
``[paraview]``   ParaView/VTK export (vtk; pyvista for pyvista_vtkhdf_steps)
``[zarr]``       stores in Zarr v3 (zarr)
``[remote]``     stores on HTTP servers and object stores (fsspec, aiohttp, s3fs),
                 virtual references to HDF5 stores (kerchunk)
``[all]``        everything above
=============  =============================================================

:func:`require` imports a module or raises :class:`MissingExtraError` naming
the extra; the CLI turns any missing optional module into that one line.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import CgstoreError

#: Top-level import name -> (distribution, extras that install it).
PROVIDERS: dict[str, tuple[str, tuple[str, ...]]] = {
    "cv2": ("opencv-python-headless", ("btf", "retrieval")),
    "OpenEXR": ("openexr", ("btf",)),
    "PIL": ("pillow", ("retrieval",)),
    "pyrtools": ("pyrtools", ("btf",)),
    "matplotlib": ("matplotlib", ("btf", "sph", "gaze", "retrieval")),
    "distributed": ("distributed", ("btf", "sph", "retrieval")),
    "meshio": ("meshio", ("sph",)),
    "ezc3d": ("ezc3d", ("gaze",)),
    "c3d": ("c3d", ("gaze",)),
    "bvhio": ("bvhio", ("gaze",)),
    "vtk": ("vtk", ("paraview",)),
    "vtkmodules": ("vtk", ("paraview",)),
    "pyvista": ("pyvista", ("paraview",)),
    "fsspec": ("fsspec", ("remote",)),
    "aiohttp": ("aiohttp", ("remote",)),
    "s3fs": ("s3fs", ("remote",)),
    "kerchunk": ("kerchunk", ("remote",)),
    "zarr": ("zarr", ("zarr",)),
}


class MissingExtraError(CgstoreError, ImportError):
    """An optional dependency is not installed; the message names the extra to install."""


#: The extra a CLI command group needs first (for the hint of a missing module).
COMMAND_EXTRAS = {"btf": "btf", "sim": "sph", "gaze": "gaze", "index": "retrieval"}
COMMAND_EXTRAS["export"] = "paraview"


def install_hint(module: str, prefer: str | None = None) -> str | None:
    """``"needs vtk: pip install 'cgstore[paraview]'"`` for an optional module, else None.

    ``prefer`` names the extra to suggest when several provide the module
    (e.g. ``"sph"`` for matplotlib in ``cgstore sim``).

    Examples
    --------
    >>> install_hint("vtkmodules.vtkIOXML")
    "needs vtk (not installed): pip install 'cgstore[paraview]' (or 'cgstore[all]')"
    >>> install_hint("matplotlib.pyplot", prefer="sph")
    "needs matplotlib (not installed): pip install 'cgstore[sph]' (or 'cgstore[all]')"
    >>> install_hint("numpy") is None
    True
    """
    top = module.split(".", 1)[0]
    if top not in PROVIDERS:
        return None
    dist, extras = PROVIDERS[top]
    extra = prefer if prefer in extras else extras[0]
    return f"needs {dist} (not installed): pip install 'cgstore[{extra}]' (or 'cgstore[all]')"


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtraError` saying which extra provides it.

    Parameters
    ----------
    module
        Import name, e.g. ``"vtkmodules.vtkIOXML"``.
    purpose
        What needs it, for the message (e.g. ``"ParaView export"``).
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        hint = install_hint(exc.name or module)
        if hint is None:
            raise
        raise MissingExtraError(f"{purpose} {hint}") from None
