"""Foreign readers for the interop tests: netCDF-C in a subprocess, HDF5/netCDF command-line tools.

netCDF-C (netCDF4-python, ``ncdump``) can crash (segfault) on files it does
not understand, so it always runs in a child process; a test then sees an
exit code, never a dead test run.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

#: netCDF4-python walks every group: {group: {variable: [dtype, shape]}} as JSON on stdout.
NETCDF4_WALK = r"""
import json, sys
import netCDF4
out = {}
def walk(g, name):
    out[name] = {v: [str(g[v].dtype), list(g[v].shape)] for v in g.variables}
    for k, sub in g.groups.items():
        walk(sub, name.rstrip("/") + "/" + k)
with netCDF4.Dataset(sys.argv[1]) as nc:
    walk(nc, "/")
    for name in sys.argv[2:]:
        grp, _, var = name.rpartition("/")
        node = nc
        for part in grp.strip("/").split("/"):
            if part:
                node = node[part]
        node[var][...]  # read the values too
print(json.dumps(out))
"""

#: ``xr.open_dataset(engine="netcdf4")`` of one group: {variable: dtype} as JSON.
XARRAY_NETCDF4 = r"""
import json, sys
import xarray as xr
with xr.open_dataset(sys.argv[1], group=sys.argv[2], engine="netcdf4") as ds:
    ds.load()
    print(json.dumps({str(k): str(v.dtype) for k, v in ds.variables.items()}))
"""


def run_python(code: str, *args: object, timeout: float = 120) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter (a crash is an exit code, e.g. -11 for SIGSEGV)."""
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def netcdf4_walk(path: Path, *read: str) -> dict:
    """Every group and variable netCDF4-python sees in ``path`` (reading ``read`` vars)."""
    proc = run_python(NETCDF4_WALK, path, *read)
    assert proc.returncode == 0, f"netCDF4-python failed (exit {proc.returncode}): {proc.stderr}"
    return json.loads(proc.stdout)


def tool(name: str) -> str:
    """Path of a command-line tool, or skip the test saying how to install it."""
    found = shutil.which(name)
    if found is None:
        package = {"ncdump": "netcdf-bin", "h5dump": "hdf5-tools", "h5ls": "hdf5-tools"}
        pytest.skip(f"{name} is not installed (apt-get install {package.get(name, name)})")
    return found


def run_tool(name: str, *args: object, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run a command-line tool (skipped where absent)."""
    return subprocess.run(
        [tool(name), *map(str, args)], capture_output=True, text=True, timeout=timeout
    )
