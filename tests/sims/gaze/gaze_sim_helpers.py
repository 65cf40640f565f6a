"""Shared bits of the gaze-model tests (imported by the test modules beside it)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / ".." / "shared" / "data"
PIG = DATA / "mocap" / "PiG_Motion-FlatFoot-Full.c3d"
PUPIL_GAZE = DATA / "eye" / "pupil_invisible_gaze.csv"

# pytest (prepend import mode) puts tests/ on sys.path, where tests/sims shadows the
# real `sims` package as a namespace package; make the repository win.
if str(ROOT) not in sys.path[:1]:
    sys.path.insert(0, str(ROOT))
for _name in ("sims", "formats", "tools"):
    _mod = sys.modules.get(_name)
    if _mod is not None and getattr(_mod, "__file__", None) is None:
        for _key in [k for k in sys.modules if k == _name or k.startswith(_name + ".")]:
            del sys.modules[_key]
