"""The mutation corpus: seed files of every registered reader, and deterministic mutations.

Seeds come from :mod:`cgstore.formats.samples` (one store per kind, written by
every writer that takes it) and from small real files under ``../shared/data/``.
A case is ``(seed, mutation, rng seed)``; :func:`make_cases` turns a count and
a global seed into the same list of cases on every run.
"""

from __future__ import annotations

import gzip
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"

#: Mutation kinds, in the order cases cycle through them.
MUTATIONS = ("truncate", "bitflip", "field", "magic")
#: Values a header field is set to: 0, -1, 2^31-1 and a huge 64-bit count.
FIELD_VALUES = (0, -1, 2**31 - 1, 2**62)


@dataclass(frozen=True)
class Seed:
    """One valid input file, how to convert it, and files that must sit beside it."""

    name: str
    path: Path
    reader: str
    options: tuple[str, ...] = ()
    companions: tuple[Path, ...] = ()
    commands: tuple[tuple[str, ...], ...] = (("convert",),)
    #: the input is the folder that holds ``path`` and its companions (image-folder BTFs)
    folder: bool = False
    #: the input is this directory tree (a Zarr store); ``path`` is the file in it damaged
    tree: Path | None = None


@dataclass(frozen=True)
class Case:
    """One damaged file to feed to cgstore."""

    case_id: str
    seed: Seed
    mutation: str
    rng_seed: int
    detail: dict = field(default_factory=dict)


def _sample_seeds(root: Path) -> list[Seed]:
    from cgstore.formats import registry, store
    from cgstore.formats import samples as sm
    from cgstore.formats.samples import sample_btf, sample_btf_factors

    seeds = []
    b = sm.sample_btf(n_dirs=6, size=16)
    f = sm.sample_btf_factors(b, rank=4)
    datasets = {  # one small dataset of every kind (small files: fast cases)
        "btf/sample": b,
        "btf_factors/sample": f,
        "btf_basis/sample": sm.sample_btf_basis(f),
        "particles/falling_cube": sm.sample_particles(n_side=5, n_frames=4),
        "gaze/synthetic_walk": sm.sample_gaze(duration_s=2.0),
        "descriptors/sample": sm.sample_descriptors(n_images=8),
    }
    all_path = root / "all_kinds.h5"
    store.write_datasets(all_path, datasets)
    seeds.append(Seed("all_kinds.h5", all_path, "cgstore"))
    for group, ds in datasets.items():
        kind = group.split("/")[0]
        path = root / f"{kind}.h5"
        store.write_datasets(path, {group: ds}, compression="gzip:4")
        commands: tuple[tuple[str, ...], ...] = (("convert",),)
        if kind == "btf_factors":
            commands = (("convert",), ("btf", "decode"))
        seeds.append(Seed(path.name, path, "cgstore", commands=commands))
    # a generic netCDF-4 (no cgstore attributes) and a netCDF-3 file
    plain = datasets["btf/sample"].copy()
    plain.attrs = {k: v for k, v in plain.attrs.items() if not k.startswith("cgstore")}
    nc4 = root / "plain_btf.nc"
    plain.to_netcdf(nc4, engine="h5netcdf")
    seeds.append(Seed(nc4.name, nc4, "netcdf", options=("kind=btf",)))
    small = sample_btf(n_dirs=4, size=8, seed=1)
    nc3 = root / "plain_btf3.nc"
    small3 = small.copy()
    small3.attrs = {k: v for k, v in small3.attrs.items() if not k.startswith("cgstore")}
    small3.astype({"reflectance": "float32"}).to_netcdf(nc3, engine="scipy")
    seeds.append(Seed(nc3.name, nc3, "netcdf", options=("kind=btf",)))
    # Bonn files, UBO2003 and ATRIUM zips written by cgstore's own writers
    factors = sample_btf_factors(small, rank=3)
    for name, fmt, ds, opts in (
        ("small.bdi", "ubo2014", small, {}),
        ("small_dfmf.btf", "ubo2014", factors, {}),
        ("small_fmf.btf", "ubo2014", factors.assign_attrs(), {"layout": "fmf"}),
        ("small_ubo2003.zip", "ubo2003", small, {}),
        ("small_atrium.zip", "atrium", small, {}),
    ):
        path = root / name
        try:
            registry.write(path, {"btf/small": ds}, fmt, **opts)
        except Exception:  # a writer that refuses this toy is simply not a seed
            continue
        seeds.append(Seed(name, path, fmt))
    # a Zarr store: its root zarr.json, an array's zarr.json or a chunk is damaged
    zarr_root = root / "kinds.zarr"
    store.write_datasets(
        zarr_root, {k: datasets[k] for k in ("particles/falling_cube", "gaze/synthetic_walk")}
    )
    position = Path("particles/falling_cube/position")
    for rel in (Path("zarr.json"), position / "zarr.json", position / "c/0/0/0"):
        name = f"kinds.zarr:{rel}"
        seeds.append(Seed(name, zarr_root / rel, "zarr", tree=zarr_root))
    # an image-folder BTF (UTIA names, 16-bit PNG): one image is damaged, the rest stay
    images = root / "small_images"
    registry.write(images, {"btf/small": sample_btf(n_dirs=2, size=8, seed=2)}, "btf_images")
    files = sorted(p for p in images.rglob("*") if p.is_file())
    seeds.append(
        Seed(images.name, files[0], "btf_images", companions=tuple(files[1:]), folder=True)
    )
    return seeds


def _shared_seeds(root: Path) -> list[Seed]:
    seeds = []
    for rel, reader in (
        ("mocap/Eb015pi.c3d", "c3d"),
        ("mocap/Eb015vr.c3d", "c3d"),
        ("bvh/walk01.bvh", "bvh"),
        ("eye/eyelink_monocular_2khz_example.asc", "eyelink_asc"),
        ("eye/pupil_invisible_blinks.csv", "pupil_labs"),
    ):
        path = SHARED / rel
        if path.is_file() and path.stat().st_size <= 400_000:
            seeds.append(Seed(path.name, path, reader))
    # the head of the (1.3 MB) Pupil Invisible gaze export: its real columns, 300 samples
    gaze = SHARED / "eye" / "pupil_invisible_gaze.csv"
    if gaze.is_file():
        head = root / "gaze.csv"
        with open(gaze, "rb") as fh:
            head.write_bytes(b"".join(fh.readline() for _ in range(301)))
        seeds.append(Seed("gaze.csv", head, "pupil_labs"))
    # a generic tracker CSV with a column map, and a BIDS eyetrack recording
    csv = root / "tracker.csv"
    rows = ["t_ms;elev;yaw"] + [f"{16.667 * i:.3f};{10 - i};{i % 7}" for i in range(120)]
    csv.write_text("\n".join(rows) + "\n")
    seeds.append(
        Seed(
            csv.name,
            csv,
            "gaze_csv",
            options=(
                "columns=time=t_ms,eye_elevation=elev,eye_yaw=yaw",
                "time_unit=ms",
                "rate_hz=60",
            ),
        )
    )
    bids_dir = root / "bids"
    bids_dir.mkdir(exist_ok=True)
    tsv = bids_dir / "sub-01_task-walk_recording-eye1_physio.tsv.gz"
    body = "\n".join(f"{1000 + 2 * i}\t960\t{540 + i}\t3000" for i in range(200)) + "\n"
    tsv.write_bytes(gzip.compress(body.encode(), mtime=0))
    side = bids_dir / "sub-01_task-walk_recording-eye1_physio.json"
    meta = {
        "SamplingFrequency": 500,
        "StartTime": 0.0,
        "Columns": ["timestamp", "x_coordinate", "y_coordinate", "pupil_size"],
        "PhysioType": "eyetrack",
        "ScreenResolution": [1920, 1080],
        "ScreenSize": [0.6, 0.3375],
        "ScreenDistance": 0.7,
    }
    side.write_text(json.dumps(meta))
    seeds.append(Seed(tsv.name, tsv, "bids_eyetrack", companions=(side,)))
    return seeds


def build_seeds(root: Path) -> list[Seed]:
    """Write the seed files under ``root`` (real files are referenced in place)."""
    root.mkdir(parents=True, exist_ok=True)
    return _sample_seeds(root) + _shared_seeds(root)


def _mutate(data: bytes, mutation: str, rng: np.random.Generator) -> tuple[bytes, dict]:
    n = len(data)
    buf = bytearray(data)
    if mutation == "truncate":
        cut = int(rng.choice([8, 64, 512, 2048])) if rng.random() < 0.3 else int(rng.integers(n))
        cut = min(cut, n - 1)
        return bytes(buf[:cut]), {"cut": cut}
    if mutation == "bitflip":
        k = int(rng.choice([1, 4, 16]))
        span = n if rng.random() < 0.5 else min(n, 4096)
        bits = rng.integers(0, span * 8, k)
        for b in bits:
            buf[b // 8] ^= 1 << int(b % 8)
        return bytes(buf), {"bits": [int(b) for b in bits]}
    if mutation == "field":
        width = int(rng.choice([2, 4, 8]))
        value = int(rng.choice(FIELD_VALUES))
        span = max(1, min(n, 2048) - width)
        offset = int(rng.integers(0, span)) // width * width
        order = "little" if rng.random() < 0.75 else "big"
        lim = 1 << (8 * width - 1)
        value = max(-lim, min(lim - 1, value))
        buf[offset : offset + width] = value.to_bytes(width, order, signed=True)
        return bytes(buf), {"offset": offset, "width": width, "value": value, "order": order}
    if mutation == "magic":
        keep = min(n, 16)
        rest = rng.integers(0, 256, n - keep, dtype=np.uint8).tobytes()
        return bytes(buf[:keep]) + rest, {"kept": keep}
    raise ValueError(mutation)


def make_cases(seeds: list[Seed], count: int, *, global_seed: int = 0) -> list[Case]:
    """``count`` cases cycling over seeds and mutations, each with its own rng seed."""
    cases = []
    for i in range(count):
        seed = seeds[i % len(seeds)]
        mutation = MUTATIONS[(i // len(seeds)) % len(MUTATIONS)]
        cases.append(Case(f"{i:05d}", seed, mutation, global_seed * 1_000_003 + i))
    return cases


def materialize(case: Case, root: Path) -> Path:
    """Write the damaged file of ``case`` (and its companions) under ``root``; its path."""
    folder = root / case.case_id
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(case.rng_seed)
    data, detail = _mutate(case.seed.path.read_bytes(), case.mutation, rng)
    case.detail.update(detail)
    if case.seed.tree is not None:  # a copy of the whole tree with one file damaged
        tree = folder / case.seed.tree.name
        shutil.copytree(case.seed.tree, tree, dirs_exist_ok=True)
        (tree / case.seed.path.relative_to(case.seed.tree)).write_bytes(data)
        return tree
    target = folder / case.seed.path.name
    target.write_bytes(data)
    for comp in case.seed.companions:
        shutil.copyfile(comp, folder / comp.name)
    return folder if case.seed.folder else target
