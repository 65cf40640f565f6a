"""Reading cgstore Zarr v3 stores: the node tree, strict chunk reads, one dataset as xarray.

zarr fills a chunk that is not there with the array's ``fill_value``,
silently. A cgstore writer stores every chunk (``write_empty_chunks``), so
here a missing chunk is damage: :class:`StrictStore` refuses it with a
:class:`~cgstore.formats.errors.StoreError` naming the store, the array and the
chunk, and :func:`missing_chunks` finds every one (``cgstore validate``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from zarr.storage import WrapperStore

from .errors import FormatError, StoreError, where
from .storage import ZARR_JSON, filesystem, is_url, local_path, one_line, remote_error

if TYPE_CHECKING:
    import xarray as xr
    import zarr

#: Keys that hold metadata (a missing one means "no such node", not damage).
METADATA_NAMES = frozenset({ZARR_JSON, ".zarray", ".zgroup", ".zattrs", ".zmetadata"})


def _split_chunk_key(key: str) -> tuple[str, str]:
    """``("btf/x/reflectance", "c/0/1")`` of a default-encoded chunk key."""
    parts = key.split("/")
    if "c" in parts:
        i = len(parts) - 1 - parts[::-1].index("c")
        return "/".join(parts[:i]), "/".join(parts[i:])
    return "/".join(parts[:-1]), parts[-1]


#: Bytes and reads served by every :class:`StrictStore` of this process (for benchmarks).
READ_STATS = {"bytes": 0, "reads": 0}


class StrictStore(WrapperStore):
    """A read-only zarr store on which a missing chunk is an error, not fill values.

    Transport failures (connection refused, access denied, timeouts) are
    turned into one-line :class:`StoreError` messages naming the store.
    """

    def __init__(self, store: Any, label: str) -> None:
        super().__init__(store)
        self.label = label

    def _with_store(self, store: Any) -> StrictStore:
        return type(self)(store, self.label)

    def _missing(self, key: str) -> StoreError:
        array, chunk = _split_chunk_key(key)
        group, _, name = array.rpartition("/")
        return StoreError(
            f"{where(self.label, group or '/', name)}: chunk {chunk} is missing (the store is "
            "incomplete: an interrupted copy or a deleted object); rewrite the dataset"
        )

    async def get(self, key: str, prototype: Any, byte_range: Any = None) -> Any:
        try:
            value = await self._store.get(key, prototype, byte_range)
        except StoreError:
            raise
        except Exception as exc:  # noqa: BLE001 - every transport failure becomes one line
            raise remote_error(self.label, exc, f"cannot read {key}") from None
        if value is None and key.rsplit("/", 1)[-1] not in METADATA_NAMES:
            raise self._missing(key)
        if value is not None:
            READ_STATS["bytes"] += len(value)
            READ_STATS["reads"] += 1
        return value

    async def get_partial_values(self, prototype: Any, key_ranges: Any) -> list[Any]:
        key_ranges = list(key_ranges)
        try:
            values = await self._store.get_partial_values(prototype, key_ranges)
        except Exception as exc:  # noqa: BLE001
            raise remote_error(self.label, exc) from None
        for (key, _), value in zip(key_ranges, values, strict=True):
            if value is None and key.rsplit("/", 1)[-1] not in METADATA_NAMES:
                raise self._missing(key)
        return values


# --------------------------------------------------------------------------- the node tree


def listable(target: Any) -> bool:
    """Whether the store's keys can be listed (not a plain ``http(s)://`` server)."""
    return not (is_url(target) and str(target).startswith(("http://", "https://")))


def list_keys(target: Any, storage_options: Mapping[str, Any] | None = None) -> dict[str, int]:
    """``{key: size in bytes}`` of every object of the store (hidden names left out)."""
    found: dict[str, int] = {}
    if is_url(target):
        fs, root = filesystem(target, storage_options)
        root = root.rstrip("/")
        try:
            listing = fs.find(root, detail=True)
        except Exception as exc:  # noqa: BLE001
            raise remote_error(target, exc, "cannot be listed") from None
        for name, info in listing.items():
            key = name[len(root) :].lstrip("/")
            if key and not any(p.startswith(".") for p in key.split("/")):
                found[key] = int(info.get("size") or 0)
        return found
    base = local_path(target)
    for folder, dirs, files in os.walk(base):
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        rel = os.path.relpath(folder, base)
        for name in files:
            if not name.startswith("."):
                key = name if rel == "." else f"{rel}/{name}".replace(os.sep, "/")
                found[key] = os.path.getsize(os.path.join(folder, name))
    return found


def read_json(target: Any, key: str, storage_options: Mapping[str, Any] | None = None) -> Any:
    """The JSON document ``key`` of the store, or ``None`` if there is none."""
    try:
        if is_url(target):
            fs, root = filesystem(target, storage_options)
            try:
                text = fs.cat_file(f"{root.rstrip('/')}/{key}")
            except FileNotFoundError:
                return None
        else:
            path = local_path(target) / key
            if not path.is_file():
                return None
            text = path.read_bytes()
    except StoreError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise remote_error(target, exc, f"cannot read {key}") from None
    try:
        return json.loads(text)
    except ValueError as exc:
        raise FormatError(f"{target}: {key} is not valid JSON ({exc})") from None


def node_documents(
    target: Any, storage_options: Mapping[str, Any] | None = None
) -> dict[str, dict[str, Any]]:
    """``{node path: zarr.json document}`` of every node (``""`` is the root).

    Stores that can be listed (local, object stores) are walked, so the tree
    is what is there; a store on a plain web server cannot be listed and is
    read from the consolidated metadata of its root ``zarr.json``.
    """
    if not listable(target):
        root = read_json(target, ZARR_JSON, storage_options)
        if root is None:
            return {}
        inline = (root.get("consolidated_metadata") or {}).get("metadata") or {}
        return {"": root, **{k.strip("/"): v for k, v in inline.items()}}
    keys = [
        k for k in sorted(list_keys(target, storage_options)) if k.rsplit("/", 1)[-1] == ZARR_JSON
    ]
    docs = {}
    for key, doc in zip(keys, read_jsons(target, keys, storage_options), strict=True):
        if isinstance(doc, dict):
            docs[key[: -len(ZARR_JSON)].rstrip("/")] = doc
    return docs


def read_jsons(
    target: Any, keys: list[str], storage_options: Mapping[str, Any] | None
) -> list[Any]:
    """The JSON documents ``keys`` of the store (fetched concurrently from object stores)."""
    if not is_url(target) or not keys:
        return [read_json(target, k, storage_options) for k in keys]
    fs, root = filesystem(target, storage_options)
    paths = [f"{root.rstrip('/')}/{k}" for k in keys]
    try:
        texts = fs.cat(paths, on_error="omit")
    except Exception as exc:  # noqa: BLE001
        raise remote_error(target, exc, "cannot read its metadata") from None
    out = []
    for key, path in zip(keys, paths, strict=True):
        try:
            out.append(json.loads(texts[path]) if path in texts else None)
        except ValueError as exc:
            raise FormatError(f"{target}: {key} is not valid JSON ({exc})") from None
    return out


def check_root(target: Any, storage_options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The root attributes of a cgstore Zarr store, or a one-line error."""
    from .store import STORE_VERSION

    doc = read_json(target, ZARR_JSON, storage_options)
    if doc is None:
        raise StoreError(f"{target}: no such Zarr store (no {ZARR_JSON} at its root)")
    if doc.get("zarr_format") != 3 or doc.get("node_type") != "group":
        raise FormatError(
            f"{target}: root {ZARR_JSON} is not a Zarr v3 group (zarr_format "
            f"{doc.get('zarr_format')!r}, node_type {doc.get('node_type')!r})"
        )
    attrs = doc.get("attributes") or {}
    version = attrs.get("cgstore_version")
    if version is None:
        raise StoreError(f"{target}: a Zarr store but not a cgstore store (no cgstore_version)")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise StoreError(
            f"{target}: root cgstore_version is {version!r}, not a cgstore store version "
            f"(expected an integer 1..{STORE_VERSION})"
        )
    if version > STORE_VERSION:
        raise StoreError(
            f"{target}: root cgstore_version is {version}, newer than the store version "
            f"{STORE_VERSION} this cgstore knows; upgrade cgstore to read it"
        )
    return attrs


def list_datasets(target: Any, storage_options: Mapping[str, Any] | None = None) -> list[Any]:
    """Every group of the store that carries ``cgstore_kind``, in path order."""
    from .schemas import KIND_ATTR, VERSION_ATTR
    from .store import DatasetInfo

    check_root(target, storage_options)
    found = []
    for path, doc in node_documents(target, storage_options).items():
        attrs = doc.get("attributes") or {}
        if path and doc.get("node_type") == "group" and KIND_ATTR in attrs:
            version = attrs.get(VERSION_ATTR, 0)
            found.append(
                DatasetInfo(
                    "/" + path, str(attrs[KIND_ATTR]), version if isinstance(version, int) else 0
                )
            )
    return found


def open_root(target: Any, storage_options: Mapping[str, Any] | None = None) -> zarr.Group:
    """The root group of a cgstore Zarr store, read-only (missing chunks refused)."""
    import zarr

    from .storage import zarr_store

    check_root(target, storage_options)
    store = zarr_store(target, mode="r", storage_options=storage_options)
    try:
        return zarr.open_group(store, mode="r", zarr_format=3, use_consolidated=False)
    except StoreError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise StoreError(f"{target}: cannot be opened as Zarr ({one_line(exc)})") from None


def check_arrays(target: Any, docs: Mapping[str, Any], group: str = "/") -> None:
    """Refuse arrays (of ``group``, or all) whose codecs or data types cannot be decoded here."""
    from zarr.core.metadata.v3 import ArrayV3Metadata

    prefix = group.strip("/") + "/" if group.strip("/") else ""
    for path, doc in docs.items():
        if not path.startswith(prefix) or doc.get("node_type") != "array":
            continue
        parent, _, name = path.rpartition("/")
        if prefix and parent != prefix.rstrip("/"):
            continue
        try:
            ArrayV3Metadata.from_dict(dict(doc))
        except Exception as exc:  # noqa: BLE001 - zarr raises several types here
            codecs = [c.get("name") if isinstance(c, dict) else c for c in doc.get("codecs", [])]
            text = one_line(exc)
            if "codec" in text.lower():
                raise FormatError(
                    f"{where(target, parent or '/', name)}: uses a codec that is not installed "
                    f"(codecs {', '.join(map(str, codecs))}: {text}); install the package "
                    "that provides it"
                ) from None
            raise FormatError(
                f"{where(target, parent or '/', name)}: its {ZARR_JSON} cannot be read ({text})"
            ) from None


def _strings_as_objects(ds: xr.Dataset) -> xr.Dataset:
    """numpy ``StringDType`` variables (zarr's ``string``) as object arrays, like h5netcdf."""
    names = [n for n, v in ds.variables.items() if v.dtype.kind == "T"]
    for name in names:
        var = ds.variables[name]
        ds[name] = var.copy(data=np.asarray(var.values, dtype=object))
    return ds


def open_dataset(
    target: Any,
    group: str,
    *,
    storage_options: Mapping[str, Any] | None = None,
    drop_variables: Any = None,
    chunks: Any = None,
) -> xr.Dataset:
    """``group`` of a cgstore Zarr store as a lazy xarray Dataset (not yet validated)."""

    from .storage import zarr_store

    docs = node_documents(target, storage_options)
    group = "/" + group.strip("/")
    if group.strip("/") not in docs:
        raise StoreError(f"{where(target, group)}: no such group")
    check_arrays(target, docs, group)
    store = zarr_store(target, mode="r", storage_options=storage_options)
    return open_xarray(
        store,
        target,
        group,
        zarr_format=3,
        consolidated=False,
        drop_variables=drop_variables,
        chunks=chunks,
    )


def open_xarray(
    store: Any, target: Any, group: str, *, zarr_format: int, consolidated: bool, **kwargs: Any
) -> xr.Dataset:
    """``group`` of a zarr ``store`` opened by xarray, raw (no time or mask decoding), strings
    as objects; any failure is one :class:`StoreError` line naming ``target`` and ``group``."""
    import xarray as xr

    try:
        ds = xr.open_dataset(
            store,
            group=group.strip("/"),
            engine="zarr",
            zarr_format=zarr_format,
            consolidated=consolidated,
            decode_times=False,
            decode_timedelta=False,
            **kwargs,
        )
    except (StoreError, FormatError):
        raise
    except Exception as exc:  # noqa: BLE001
        raise StoreError(f"{where(target, group)}: cannot be read ({one_line(exc)})") from None
    ds.encoding["source"] = str(target)  # blocks that fail to decode name the store
    return _strings_as_objects(ds)


def missing_chunks(target: Any, storage_options: Mapping[str, Any] | None = None) -> list[str]:
    """One problem line per array of the store that lacks chunks (empty: complete).

    Stores that cannot be listed (HTTP) are not checked here; reading a
    missing chunk fails all the same (:class:`StrictStore`).
    """
    if not listable(target):
        return []
    keys = list_keys(target, storage_options)
    problems = []
    for path, doc in node_documents(target, storage_options).items():
        if doc.get("node_type") != "array":
            continue
        shape = [int(s) for s in doc.get("shape", [])]
        grid = (doc.get("chunk_grid") or {}).get("configuration", {}).get("chunk_shape", shape)
        if any(s == 0 for s in shape):
            continue
        counts = [math.ceil(s / max(int(c), 1)) for s, c in zip(shape, grid, strict=False)]
        sep = ((doc.get("chunk_key_encoding") or {}).get("configuration") or {}).get(
            "separator", "/"
        )
        lost = []
        for idx in itertools.product(*(range(n) for n in counts)):
            key = f"{path}/c" + "".join(f"{sep}{i}" for i in idx) if idx else f"{path}/c"
            if key not in keys:
                lost.append(key[len(path) + 1 :])
        if lost:
            group, _, name = path.rpartition("/")
            more = f" and {len(lost) - 1} more" if len(lost) > 1 else ""
            problems.append(
                f"{where(target, group or '/', name)}: chunk {lost[0]}{more} missing "
                f"(of {int(np.prod(counts))}); the store is incomplete"
            )
    return problems
