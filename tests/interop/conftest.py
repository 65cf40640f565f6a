"""The interop tests import their helpers (``foreign``) and the Bonn fixtures by module name."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for folder in (HERE, HERE.parent / "formats" / "btf"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
