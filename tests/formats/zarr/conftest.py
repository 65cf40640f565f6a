"""Real servers on 127.0.0.1 for the Zarr tests: moto's S3 server and a plain HTTP server."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from object_servers import MotoS3, serve_directory  # noqa: E402


@pytest.fixture(scope="session")
def s3():
    """A moto S3 server (subprocess) with authentication on, a user's keys and a bucket."""
    pytest.importorskip("s3fs")
    with MotoS3.start() as server:
        yield server


@pytest.fixture()
def http_root(tmp_path):
    """``(folder, base URL, server)``: ``folder`` served by ``http.server`` (byte ranges)."""
    pytest.importorskip("aiohttp")
    folder = tmp_path / "www"
    folder.mkdir()
    with serve_directory(folder) as (url, server):
        yield folder, url, server
