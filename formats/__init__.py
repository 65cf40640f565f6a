"""Files: schemas, the store, readers of foreign formats, the xarray backend, VTK export.

``import formats`` stays cheap: heavy libraries (xarray, h5py, VTK) are
imported inside the functions that need them.
"""

from .errors import CgstoreError, FormatError, NumericalError, SchemaError, StoreError

__all__ = ["CgstoreError", "FormatError", "NumericalError", "SchemaError", "StoreError"]
