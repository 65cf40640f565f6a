"""Building a ``descriptors`` index of an image tree: parallel, resumable, checksummed.

:func:`build_index` walks folders (labels and domains from ``domain/class/file``
paths, or from a CSV), computes every descriptor of every image in worker
processes, trains the visual vocabulary (k-means) on a seeded sample, and
writes one validated ``descriptors`` dataset. Unreadable images are reported
and skipped, never fatal. Images with no structure (constant, all black,
under 8 px a side: they tie with each other and rank arbitrarily) are
indexed, marked in the ``structure`` variable and reported (refused with
``strict``).

Resuming: when ``out`` already holds an index built with the same parameters,
images whose path and SHA-256 are already there are skipped, changed ones are
re-described, and the index group is rewritten atomically (``store.write_dataset``
with ``if_exists="replace_group"``) from the existing plus the new rows. The build also
checkpoints this way every ``checkpoint_every`` images, so a killed build
resumes where its last checkpoint left it. (``image`` is not an unlimited
dimension in the schema, hence rewrite rather than append.)
"""

from __future__ import annotations

import contextlib
import csv
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from cgstore.formats.errors import CgstoreError, FormatError, StoreError

from .describe import Parameters, describe_image
from .imageio import IMAGE_EXTENSIONS, read_image, sha256_file, structure_problem

#: Default group of the index in its store.
DEFAULT_GROUP = "descriptors"
#: Label of distractor images (never relevant to any query).
DISTRACTOR_LABEL = ""


@dataclass(frozen=True)
class ImageRecord:
    """An image to index: its path, class label and domain."""

    path: Path
    label: str
    domain: str


@dataclass
class BuildReport:
    """What a build did."""

    indexed: int = 0
    new: int = 0
    skipped: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)
    no_structure: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def images_per_second(self) -> float:
        """Throughput of the images described in this run."""
        return self.new / self.seconds if self.seconds > 0 else 0.0


# --------------------------------------------------------------------------- finding images


def _is_image(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".")


def find_images(
    inputs: Sequence[str | os.PathLike],
    *,
    labels_csv: str | os.PathLike | None = None,
    distractors: Sequence[str | os.PathLike] = (),
) -> list[ImageRecord]:
    """Image files under ``inputs`` with labels and domains.

    Labels come from the path: ``.../domain/class/file`` gives (class, domain);
    a file directly in ``root/class/`` takes ``root``'s name as domain. With
    ``labels_csv`` (columns ``path,label[,domain]``, paths relative to the CSV's
    folder or absolute) the CSV decides. Images under ``distractors`` get the
    label ``""`` (never relevant) and domain ``"distractor"``.

    Raises
    ------
    StoreError
        An input does not exist.
    """
    table: dict[Path, tuple[str, str]] = {}
    if labels_csv is not None:
        base = Path(labels_csv).parent
        try:
            with open(labels_csv, newline="") as fh:
                reader = csv.DictReader(fh)
                if not reader.fieldnames or not {"path", "label"} <= set(reader.fieldnames):
                    raise FormatError(
                        f"{labels_csv}: expected CSV columns path,label[,domain]; "
                        f"found {', '.join(reader.fieldnames or []) or 'none'}"
                    )
                for row in reader:
                    p = Path(row["path"])
                    p = (p if p.is_absolute() else base / p).resolve()
                    table[p] = (row["label"], row.get("domain") or "")
        except OSError as exc:
            raise StoreError(f"{labels_csv}: cannot be read ({exc.strerror})") from None
    records: list[ImageRecord] = []
    seen: set[Path] = set()

    def add(p: Path, label: str, domain: str) -> None:
        rp = p.resolve()
        if rp in seen:
            return
        seen.add(rp)
        if rp in table:
            label, domain = table[rp][0], table[rp][1] or domain
        records.append(ImageRecord(rp, label, domain))

    for root, distract in [(Path(i), False) for i in inputs] + [
        (Path(d), True) for d in distractors
    ]:
        if not root.exists():
            raise StoreError(f"{root}: no such file or folder of images")
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if _is_image(p))
        for f in files:
            if distract:
                add(f, DISTRACTOR_LABEL, "distractor")
                continue
            rel = f.relative_to(root).parts if root.is_dir() else ()
            if len(rel) >= 3:
                domain, label = rel[-3], rel[-2]
            elif len(rel) == 2:
                domain, label = root.resolve().name, rel[0]
            else:
                label = f.parent.name
                domain = f.parent.parent.name if f.parent.parent != f.parent else ""
            add(f, label, domain)
    return records


# --------------------------------------------------------------------------- workers


def _init_worker() -> None:
    import cv2
    import numba

    numba.set_num_threads(1)
    cv2.setNumThreads(1)


def _describe_job(args: tuple[int, str, dict, np.ndarray | None, bool]) -> tuple[int, Any]:
    """Worker: describe one image file; returns (position, dict) or (position, error text)."""
    pos, path, pdoc, vocab, keep_sift = args
    params = Parameters.from_json(pdoc)
    try:
        img = read_image(path)
        out = describe_image(img, params, vocab, keep_sift=keep_sift)
        out["structure"] = structure_problem(img)
    except CgstoreError as exc:
        return pos, str(exc)
    except Exception as exc:  # noqa: BLE001 - a broken image must never stop a build
        return pos, f"{path}: {type(exc).__name__}: {exc}"
    out.pop("saliency", None)
    return pos, out


def _sift_job(args: tuple[int, str, dict]) -> tuple[int, Any]:
    """Worker: dense SIFT descriptors of one image (vocabulary training), or error text."""
    from .imageio import resize_square
    from .sift_pyramid import dense_sift

    pos, path, pdoc = args
    params = Parameters.from_json(pdoc)
    try:
        img = resize_square(read_image(path), params.image_size)
        return pos, dense_sift(img, patch=params.sift_patch, step=params.sift_step)[1]
    except CgstoreError as exc:
        return pos, str(exc)
    except Exception as exc:  # noqa: BLE001
        return pos, f"{path}: {type(exc).__name__}: {exc}"


@contextlib.contextmanager
def _worker_pool(workers: int) -> Iterator[Any]:
    """One process pool for a whole build (``None``: run in-process)."""
    if workers <= 1:
        yield None
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker) as ex:
        yield ex


def _run_jobs(
    fn: Callable[[tuple], tuple[int, Any]],
    jobs: list[tuple],
    pool: Any,
    on_result: Callable[[int, Any], None],
) -> None:
    if pool is None or len(jobs) <= 1:
        for j in jobs:
            on_result(*fn(j))
        return
    chunk = max(1, min(8, len(jobs) // 16))
    for pos, res in pool.map(fn, jobs, chunksize=chunk):
        on_result(pos, res)


# --------------------------------------------------------------------------- store I/O


def read_index(path: str | os.PathLike, group: str = DEFAULT_GROUP) -> tuple[Parameters, dict]:
    """Load a whole index into memory: (parameters, {variable: numpy array}).

    Raises
    ------
    StoreError
        Missing file or group, or not a ``descriptors`` dataset.
    """
    from cgstore.formats import store

    ds = store.open_dataset(path, group=group)
    try:
        if ds.attrs.get("cgstore_kind") != "descriptors":
            raise StoreError(
                f"{path}:/{group.strip('/')}: is a {ds.attrs.get('cgstore_kind')!r} dataset, "
                "expected 'descriptors'"
            )
        params = Parameters.from_json(ds.attrs["parameters"])
        arrays = {str(n): np.asarray(ds[n].values) for n in ds.variables}
    finally:
        ds.close()
    return params, arrays


def write_index(
    path: str | os.PathLike,
    params: Parameters,
    rows: dict[str, np.ndarray],
    *,
    group: str = DEFAULT_GROUP,
    compression: str | None = None,
    overwrite: bool = True,
) -> None:
    """Write (atomically replace) an index from in-memory rows.

    ``rows`` holds ``label``, ``domain``, ``source``, ``checksum``, optionally
    ``structure``, the descriptor arrays (``image`` first), ``weights`` and
    ``vocabulary``.
    """
    from cgstore.formats import store
    from cgstore.formats.schemas import descriptors as schema

    dt = np.dtype(params.dtype)
    desc = {
        k: np.asarray(rows[k]).astype(dt, copy=False)
        for k in ("gist", "nhog", "fhog", "spsift", "weights")
        if k in rows and rows[k] is not None
    }
    if "gist" in desc:
        g = desc["gist"]
        desc["gist"] = g.reshape(
            g.shape[0], -1, len(params.gist_orientations), params.gist_orientations[0]
        )
    if rows.get("structure") is not None:
        desc["structure"] = np.asarray(rows["structure"], dtype=str)
    if rows.get("vocabulary") is not None:
        desc["vocabulary"] = np.asarray(rows["vocabulary"], dtype=np.float32)
    ds = schema.from_numpy(
        rows["label"],
        rows["domain"],
        rows["source"],
        rows["checksum"],
        parameters=params.to_json(),
        image_size=params.image_size,
        **desc,
    )
    # float16 (opt-in) is stored as uint16 bits, the portable encoding cgstore decodes
    store.write_dataset(
        path,
        group,
        ds,
        if_exists="replace_group" if overwrite else "fail",
        compression=compression,
        half="bits" if dt == np.float16 else "float32",
    )


# --------------------------------------------------------------------------- build


def _train_vocabulary(
    records: list[ImageRecord], params: Parameters, pool: Any, progress: bool = False
) -> np.ndarray:
    from cgstore.formats.progress import progress_bar

    from .sift_pyramid import kmeans_vocabulary

    rng = np.random.default_rng(params.vocab_seed)
    n_img = min(params.vocab_images, len(records))
    chosen = sorted(rng.choice(len(records), n_img, replace=False).tolist())
    pdoc = params.to_json()
    jobs = [(i, str(records[i].path), pdoc) for i in chosen]
    pools: list[np.ndarray] = []

    with progress_bar(len(jobs), "vocabulary: SIFT", enabled=progress, unit="img") as bar:

        def take(pos: int, res: Any) -> None:
            bar.update(1)
            if not isinstance(res, str):
                pools.append(res)

        _run_jobs(_sift_job, jobs, pool, take)
    if not pools:
        raise StoreError(
            f"no readable image among the {len(jobs)} sampled to train the visual vocabulary"
        )
    allx = np.concatenate(pools)
    if len(allx) > params.vocab_sample:
        allx = allx[np.sort(rng.choice(len(allx), params.vocab_sample, replace=False))]
    if len(allx) < params.words:
        raise StoreError(
            f"only {len(allx)} SIFT descriptors for a {params.words}-word vocabulary; "
            "index more images or lower --words"
        )
    return kmeans_vocabulary(
        allx, params.words, seed=params.vocab_seed, max_iter=params.vocab_max_iter
    )


def build_index(
    inputs: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    params: Parameters | None = None,
    labels_csv: str | os.PathLike | None = None,
    distractors: Sequence[str | os.PathLike] = (),
    workers: int | None = None,
    group: str = DEFAULT_GROUP,
    checkpoint_every: int = 256,
    compression: str | None = None,
    force: bool = False,
    strict: bool = False,
    progress: bool = False,
) -> BuildReport:
    """Index every image under ``inputs`` into the store ``out``.

    Parameters
    ----------
    inputs
        Image files or folders (``domain/class/file`` layout gives labels).
    out
        Store file. An existing index with the same parameters is resumed;
        one with other parameters is an error unless ``force``.
    params
        Extraction parameters (default :class:`Parameters`).
    labels_csv, distractors
        See :func:`find_images`.
    workers
        Worker processes (default: CPU count; 1 runs in-process).
    group
        Group of the index in ``out``.
    checkpoint_every
        Images between atomic checkpoints of the index.
    compression
        HDF5 compression (``gzip:4`` default, ``none`` for the fastest search).
    force
        Rebuild from scratch even if ``out`` holds an index.
    strict
        Refuse (:class:`FormatError`) an image with no structure (constant,
        all black, smaller than 8 px a side) instead of indexing it marked
        in the ``structure`` variable and listed in ``report.no_structure``.
    progress
        Progress bar on stderr (terminals only).

    Returns
    -------
    BuildReport
        Counts, failures ``(path, reason)`` and timing.
    """

    t0 = time.perf_counter()
    params = params or Parameters()
    workers = max(1, int(workers or os.cpu_count() or 1))
    records = find_images(inputs, labels_csv=labels_csv, distractors=distractors)
    if not records:
        raise StoreError(
            f"found no image files under {', '.join(map(str, inputs))}: expected "
            f"{'/'.join(sorted(IMAGE_EXTENSIONS))} files, in domain/class/ folders for labels"
        )
    report = BuildReport()
    rows: dict[str, list] = {k: [] for k in ("label", "domain", "source", "checksum", "structure")}
    for k in (*params.descriptors, "weights"):
        rows[k] = []
    vocab = None
    done: dict[str, str] = {}
    outp = Path(out)
    if outp.exists() and not force:
        old_params, old = read_index(outp, group)
        if not old_params.same_extraction(params):
            raise StoreError(
                f"{outp}: holds an index built with other parameters; pass --force to "
                "rebuild it, or the same --descriptors/--saliency/--words to resume"
            )
        vocab = old.get("vocabulary")
        old.setdefault("structure", np.full(len(old["source"]), "", dtype=object))
        for i in range(len(old["source"])):
            for k in rows:
                rows[k].append(old[k][i])
            done[str(old["source"][i])] = str(old["checksum"][i])
    todo: list[tuple[ImageRecord, str]] = []
    for rec in records:
        try:
            digest = sha256_file(rec.path)
        except OSError as exc:
            report.failed.append((str(rec.path), f"cannot be read ({exc.strerror})"))
            continue
        if done.get(str(rec.path)) == digest:
            report.skipped += 1
            continue
        todo.append((rec, digest))
    changed = {str(r.path) for r, _ in todo} & set(done)
    if changed:  # re-describe changed files: drop their old rows
        keep = [i for i, s in enumerate(rows["source"]) if str(s) not in changed]
        rows = {k: [v[i] for i in keep] for k, v in rows.items()}
    pdoc = params.to_json()
    with _worker_pool(min(workers, max(1, len(todo)))) as pool:
        if "spsift" in params.descriptors and vocab is None and todo:
            vocab = _train_vocabulary([r for r, _ in todo], params, pool, progress)
        _describe_all(
            todo,
            rows,
            params,
            pdoc,
            vocab,
            pool,
            report,
            progress,
            strict,
            checkpoint_every,
            lambda: _checkpoint(outp, params, rows, vocab, group, compression),
        )
    if not rows["source"]:
        raise StoreError(
            f"no readable image could be indexed from {', '.join(map(str, inputs))} "
            f"({len(report.failed)} unreadable)"
        )
    if not todo and not outp.exists():
        _checkpoint(outp, params, rows, vocab, group, compression)
    report.indexed = len(rows["source"])
    report.seconds = time.perf_counter() - t0
    return report


def _checkpoint(
    outp: Path, params: Parameters, rows: dict, vocab: Any, group: str, compression: Any
) -> None:
    """Atomically rewrite the index with every row so far."""
    if rows["source"]:
        arrays = {k: np.asarray(v) for k, v in rows.items()}
        arrays["vocabulary"] = vocab
        write_index(outp, params, arrays, group=group, compression=compression)


def _describe_all(
    todo: list,
    rows: dict,
    params: Parameters,
    pdoc: dict,
    vocab: Any,
    pool: Any,
    report: BuildReport,
    progress: bool,
    strict: bool,
    checkpoint_every: int,
    checkpoint: Callable[[], None],
) -> None:
    """Describe the ``todo`` images in batches, checkpointing after each batch."""
    from cgstore.formats.progress import progress_bar

    with progress_bar(len(todo), "index", enabled=progress, unit="img") as bar:
        for b0 in range(0, len(todo), max(1, checkpoint_every)):
            batch = todo[b0 : b0 + max(1, checkpoint_every)]
            jobs = [(i, str(r.path), pdoc, vocab, False) for i, (r, _) in enumerate(batch)]

            def take(pos: int, res: Any, batch: list = batch) -> None:
                rec, digest = batch[pos]
                bar.update(1)
                if isinstance(res, str):
                    report.failed.append((str(rec.path), res))
                    return
                if res["structure"]:
                    if strict:
                        raise FormatError(
                            f"{rec.path}: {res['structure']} image, nothing to describe "
                            "(refused in strict mode)"
                        )
                    report.no_structure.append((str(rec.path), res["structure"]))
                rows["label"].append(rec.label)
                rows["domain"].append(rec.domain)
                rows["source"].append(str(rec.path))
                rows["checksum"].append(digest)
                rows["structure"].append(res["structure"])
                for k in (*params.descriptors, "weights"):
                    rows[k].append(np.asarray(res[k]))
                report.new += 1

            _run_jobs(_describe_job, jobs, pool, take)
            checkpoint()
