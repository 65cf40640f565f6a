"""Files: schemas, the store, readers of foreign formats, the xarray backend, VTK export.

``import cgstore.formats`` stays cheap: heavy libraries (xarray, h5py, VTK) are
imported inside the functions that need them.
"""

from .errors import (
    CgstoreError,
    FormatError,
    NumericalError,
    ParameterError,
    SchemaError,
    StoreError,
)

__all__ = [
    "CgstoreError",
    "FormatError",
    "NumericalError",
    "ParameterError",
    "SchemaError",
    "StoreError",
]
