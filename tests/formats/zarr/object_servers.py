"""Servers the remote-storage tests run for real on 127.0.0.1 (never a mocked client).

:class:`MotoS3` starts ``moto_server`` (moto's standalone S3-compatible server)
as a subprocess with IAM authentication enforced, creates a user with an
access key and a bucket; :func:`serve_directory` serves a folder with
``http.server``, honouring ``Range`` requests like a static web server.
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import io
import json
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: IAM actions moto allows before it enforces authentication (readiness probe + user setup).
SETUP_ACTIONS = 4
ALLOW_ALL = {
    "Version": "2012-10-17",
    "Statement": [{"Effect": "Allow", "Action": "*", "Resource": "*"}],
}


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on (bound, read, closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class MotoS3:
    """A running moto S3 server: endpoint, a user's keys and a bucket."""

    endpoint: str
    key: str
    secret: str
    bucket: str
    process: subprocess.Popen

    def options(self, **changes: Any) -> dict[str, Any]:
        """fsspec/s3fs storage options for this server (``changes`` override them)."""
        return {
            "key": self.key,
            "secret": self.secret,
            "client_kwargs": {"endpoint_url": self.endpoint, "region_name": "us-east-1"},
            **changes,
        }

    def url(self, name: str | None = None) -> Any:
        """A fresh ``s3://bucket/NAME`` as a :class:`StoreURL` carrying the options."""
        from cgstore.formats.storage import StoreURL

        return StoreURL(
            f"s3://{self.bucket}/{name or uuid.uuid4().hex[:8] + '.zarr'}", self.options()
        )

    def filesystem(self) -> Any:
        import s3fs

        return s3fs.S3FileSystem(**self.options())

    @classmethod
    @contextlib.contextmanager
    def start(cls) -> Iterator[MotoS3]:
        import boto3

        port = free_port()
        exe = Path(sys.executable).with_name("moto_server")
        env = dict(os.environ, INITIAL_NO_AUTH_ACTION_COUNT=str(SETUP_ACTIONS))
        proc = subprocess.Popen(
            [str(exe), "-H", "127.0.0.1", "-p", str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
        endpoint = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    urllib.request.urlopen(endpoint + "/moto-api/", timeout=2).close()
                    break
                except OSError:
                    if proc.poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError("moto_server did not start") from None
                    time.sleep(0.1)
            anon = {"aws_access_key_id": "setup", "aws_secret_access_key": "setup"}
            iam = boto3.client("iam", endpoint_url=endpoint, region_name="us-east-1", **anon)
            iam.create_user(UserName="cgstore")
            iam.put_user_policy(
                UserName="cgstore", PolicyName="all", PolicyDocument=json.dumps(ALLOW_ALL)
            )
            key = iam.create_access_key(UserName="cgstore")["AccessKey"]
            server = cls(endpoint, key["AccessKeyId"], key["SecretAccessKey"], "cgstore-test", proc)
            boto3.client(
                "s3",
                endpoint_url=endpoint,
                region_name="us-east-1",
                aws_access_key_id=server.key,
                aws_secret_access_key=server.secret,
            ).create_bucket(Bucket=server.bucket)
            yield server
        finally:
            proc.kill()
            proc.wait(timeout=30)


class RangeHandler(http.server.SimpleHTTPRequestHandler):
    """``SimpleHTTPRequestHandler`` that answers ``Range: bytes=a-b`` with 206 (like nginx)."""

    def log_message(self, *args: Any) -> None:  # quiet
        pass

    def send_head(self) -> Any:
        path = self.translate_path(self.path)
        if not os.path.isfile(path):
            return super().send_head()
        with open(path, "rb") as fh:
            data = fh.read()
        rng = self.headers.get("Range")
        if rng and rng.startswith("bytes="):
            lo, _, hi = rng[6:].partition("-")
            lo, hi = int(lo), min(int(hi) if hi else len(data) - 1, len(data) - 1)
            body = data[lo : hi + 1]
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {lo}-{hi}/{len(data)}")
        else:
            body = data
            self.send_response(200)
        self.server.bytes_served += len(body)  # type: ignore[attr-defined]
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Accept-Ranges", "bytes")
        self.end_headers()
        return io.BytesIO(body)


@contextlib.contextmanager
def serve_directory(folder: Path) -> Iterator[tuple[str, Any]]:
    """Serve ``folder`` on 127.0.0.1 (a free port) while the block runs.

    Yields ``(base URL, server)``; ``server.bytes_served`` counts the body bytes sent.
    """
    handler = functools.partial(RangeHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    server.bytes_served = 0  # type: ignore[attr-defined]
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}", server
    finally:
        server.shutdown()
        server.server_close()
