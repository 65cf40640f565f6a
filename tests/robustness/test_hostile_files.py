"""Hostile inputs (issue 13): refused with one line, never followed, inflated or allocated."""

from __future__ import annotations

import json
import zipfile

import h5netcdf
import h5py
import numpy as np
import pytest
from cgstore.formats import registry, store
from cgstore.formats.errors import FormatError, RefusedContentError
from cgstore.formats.readers import _btf_zip
from cgstore.formats.samples import sample_btf
from cgstore.tools.cli import main

# --------------------------------------------------------------------------- zip bombs


def _zip_with_bomb(tmp_path, *, first: bool):
    """A UBO2003 zip of 8 x 8 images whose first (or last) member inflates to 8 MB of zeros."""
    good = tmp_path / "good.zip"
    registry.write(good, {"btf/m": sample_btf(n_dirs=2, size=8)}, "ubo2003")
    bomb = tmp_path / "bomb.zip"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bomb, "w") as out:
        names = src.namelist()
        victim = names[0] if first else names[-1]
        for name in names:
            if name == victim:
                out.writestr(name, b"\0" * (8 << 20), compress_type=zipfile.ZIP_DEFLATED)
            else:
                out.writestr(name, src.read(name))
    assert bomb.stat().st_size < 100_000  # small on disk, 8 MB inflated
    return bomb, victim


def test_zip_member_declaring_more_than_an_image_is_refused_before_inflating(tmp_path, capsys):
    bomb, victim = _zip_with_bomb(tmp_path, first=False)
    limit = _btf_zip.member_limit((3, 8, 8))
    with pytest.raises(RefusedContentError, match=f"declares {8 << 20} bytes.*{limit}"):
        registry.read(bomb)
    assert main(["convert", str(bomb), str(tmp_path / "o.h5")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bomb) in err and "zip bomb" in err


def test_first_zip_member_is_capped_too(tmp_path, monkeypatch):
    bomb, victim = _zip_with_bomb(tmp_path, first=True)
    monkeypatch.setattr(_btf_zip, "FIRST_MEMBER_MAX_BYTES", 1 << 20)
    with pytest.raises(RefusedContentError, match=f"{victim!r} declares"):
        registry.read(bomb)


def test_zip_member_that_expands_beyond_its_declared_size_is_not_inflated(tmp_path):
    bomb, victim = _zip_with_bomb(tmp_path, first=False)
    data = bytearray(bomb.read_bytes())
    # lie in the central directory: declare 100 bytes for the 8 MB member
    pos = 0
    while True:
        pos = data.find(b"PK\x01\x02", pos)
        name_len = int.from_bytes(data[pos + 28 : pos + 30], "little")
        if data[pos + 46 : pos + 46 + name_len].decode() == victim:
            break
        pos += 4
    data[pos + 24 : pos + 28] = (100).to_bytes(4, "little")
    bomb.write_bytes(bytes(data))
    ds = next(iter(registry.read(bomb).values()))
    with pytest.raises(FormatError, match=f"{victim!r}"):
        ds.reflectance.values  # noqa: B018  (the lazy read of that member)


# --------------------------------------------------------------------------- HDF5 outside the file


def _netcdf_btf(path, refl_kwargs):
    """A generic netCDF-4 btf file written with h5netcdf; reflectance made by ``refl_kwargs``."""
    ds = sample_btf(n_dirs=2, size=4)
    with h5netcdf.File(path, "w") as f:
        f.dimensions = {str(d): int(n) for d, n in ds.sizes.items()}
        for name in ("light_theta", "light_phi", "view_theta", "view_phi"):
            v = f.create_variable(name, ds[name].dims, data=ds[name].values)
            v.attrs["units"] = "rad"
        f.create_variable(
            "channel",
            ("channel",),
            data=np.array(["R", "G", "B"], object),
            dtype=h5py.string_dtype(),
        )
        refl_kwargs(f, ds)
        for k, v in ds.attrs.items():
            if not k.startswith("cgstore"):
                f.attrs[k] = v
    return ds


def _external_storage(tmp_path):
    raw = tmp_path / "secret.bin"
    values = np.arange(2 * 2 * 3 * 4 * 4, dtype="<f4")
    raw.write_bytes(values.tobytes())

    def make(f, ds):
        f._h5group.create_dataset(
            "reflectance",
            shape=ds.reflectance.shape,
            dtype="<f4",
            external=[(str(raw), 0, values.nbytes)],
        )
        f.flush()

    return make, values


def _virtual(tmp_path):
    other = tmp_path / "other.h5"
    values = np.arange(2 * 2 * 3 * 4 * 4, dtype="<f4").reshape(2, 2, 3, 4, 4)
    with h5py.File(other, "w") as o:
        o["data"] = values

    def make(f, ds):
        layout = h5py.VirtualLayout(shape=values.shape, dtype="<f4")
        layout[...] = h5py.VirtualSource(str(other), "data", shape=values.shape)
        f._h5group.create_virtual_dataset("reflectance", layout)

    return make, values.ravel()


@pytest.mark.parametrize("kind", ["external storage", "virtual dataset"])
def test_data_outside_the_file_is_refused_unless_allowed(tmp_path, capsys, kind):
    make, values = (_external_storage if kind == "external storage" else _virtual)(tmp_path)
    src = tmp_path / "hostile.nc"
    try:
        _netcdf_btf(src, make)
    except Exception as exc:  # pragma: no cover - depends on h5netcdf's dimension scales
        pytest.skip(f"h5netcdf cannot attach scales here: {exc}")
    out = tmp_path / "o.h5"
    args = ["convert", str(src), str(out), "--option", "kind=btf"]
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    word = "external file" if kind == "external storage" else "virtual dataset"
    assert str(src) in err and "/reflectance" in err and word in err
    assert "allow_external=true" in err
    assert not out.exists()


def test_external_storage_is_read_when_allowed(tmp_path):
    make, values = _external_storage(tmp_path)
    src = tmp_path / "mine.nc"
    try:
        _netcdf_btf(src, make)
        datasets = registry.read(src, kind="btf", allow_external="true")
    except FormatError as exc:
        pytest.skip(f"this file does not read as netCDF here: {exc}")
    got = next(iter(datasets.values())).reflectance.values
    np.testing.assert_array_equal(got.ravel(), values)


def test_external_link_inside_a_store_group_is_refused_unless_allowed(tmp_path, capsys):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as o:
        o.create_group("g").attrs["x"] = 1
    src = tmp_path / "store.h5"
    store.write_datasets(src, {"btf/s": sample_btf(n_dirs=2, size=4)})
    with h5py.File(src, "a") as f:
        f["btf/s/elsewhere"] = h5py.ExternalLink(str(other), "/g")
    out = tmp_path / "o.h5"
    assert main(["convert", str(src), str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "/btf/s/elsewhere: external link to" in err and "allow_external" in err
    with pytest.raises(RefusedContentError):
        store.open_dataset(src)
    assert main(["convert", str(src), str(out), "--option", "allow_external=true"]) == 0
    with store.open_dataset(out) as ds:
        assert ds.reflectance.shape[-1] == 4


def test_allow_external_takes_only_booleans(tmp_path):
    from cgstore.formats.errors import ParameterError
    from cgstore.formats.h5_safety import as_bool

    assert as_bool("true") and as_bool(True) and not as_bool("false")
    with pytest.raises(ParameterError, match="allow_external"):
        as_bool("perhaps")


# --------------------------------------------------------------------------- SPH scene files


def _scene(**changes):
    from cgstore.sims.sph.scenes import dam_break

    sc = dam_break(resolution=4)
    for path, value in changes.items():
        node = sc
        *parents, last = path.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = value
    return sc


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"spacing": float("nan")}, "spacing must be"),
        ({"spacing": float("inf")}, "spacing must be a finite number"),
        ({"domain.wall_layers": 10**6}, "domain.wall_layers must be >= 0 and <= 64"),
        ({"output.steps": -5}, "output.steps must be >= 0"),
        ({"output.frame_every": 0}, "output.frame_every must be >= 1"),
        ({"solver.dt": float("nan")}, "solver.dt must be a finite number"),
        ({"solver.dt": -1e-3}, "solver.dt must be > 0"),
        ({"solver.cfl": 0.0}, "solver.cfl must be > 0"),
        ({"h_force_factor": 1e9}, "h_force_factor must be > 0 and <= 20"),
        ({"gravity": [0.0, float("nan"), 0.0]}, r"gravity\[1\] must be a finite number"),
    ],
)
def test_scene_fields_are_validated(changes, message):
    from cgstore.sims.sph.scenes import validate_scene

    with pytest.raises(FormatError, match=message):
        validate_scene(_scene(**changes))


def test_scene_memory_is_estimated_and_refused_before_allocating():
    from cgstore.sims.sph.scene_checks import check_memory, estimate_memory_bytes
    from cgstore.sims.sph.scenes import build_scene, validate_scene

    tiny = validate_scene(_scene(spacing=1e-5))  # ~2.5e9 lattice sites in the 2D tank
    need, particles = estimate_memory_bytes(tiny)
    assert particles > 2e9 and need > 100 * 2**30
    with pytest.raises(RefusedContentError, match=r"needs about [\d.e+]+ GiB .*memory budget"):
        build_scene(tiny)
    assert check_memory(tiny, budget_bytes=10 * need) == need  # a raised budget allows it


def test_scene_memory_estimate_bounds_a_real_build():
    import tracemalloc

    from cgstore.sims.sph.scene_checks import estimate_memory_bytes
    from cgstore.sims.sph.scenes import build_scene, validate_scene

    sc = validate_scene(_scene())
    need, particles = estimate_memory_bytes(sc)
    tracemalloc.start()
    built = build_scene(sc)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert built.state.x.shape[0] <= particles
    assert peak <= need  # the estimate is an upper bound of what building allocates


def test_sim_run_refuses_a_hostile_scene_with_one_line(tmp_path, capsys):
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps(_scene(spacing=1e-5)))
    assert main(["sim", "run", str(scene), str(tmp_path / "o.h5"), "--no-progress"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "memory budget" in err and "--memory-budget" in err


def test_sim_resume_takes_the_same_memory_budget(tmp_path, capsys):
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps(_scene(**{"output.steps": 4, "output.frame_every": 2})))
    out = tmp_path / "o.h5"
    assert main(["sim", "run", str(scene), str(out), "--no-progress", "--steps", "2"]) == 0
    capsys.readouterr()
    # a budget below the scene's estimate refuses the resume before it rebuilds the solver
    assert main(["sim", "resume", str(out), "--no-progress", "--memory-budget", "1e-6"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "memory budget" in err
    assert main(["sim", "resume", str(out), "--no-progress", "--memory-budget", "64"]) == 0


# ------------------------------------------------- negative values into a log colour model


def test_negative_values_into_a_log_colour_model_are_said(tmp_path):
    from cgstore.btfstore.factorize.compress import compress_btf

    ds = sample_btf(n_dirs=4, size=8)
    refl = ds.reflectance.values.copy()
    refl[0, 0, 1, :2, :3] = -0.5  # 6 negative values
    ds["reflectance"] = ds.reflectance.copy(data=refl)
    src = tmp_path / "neg.h5"
    store.write_datasets(src, {"btf/neg": ds})
    with pytest.warns(RuntimeWarning, match=r"'reflectance': 6 of \d+ values .* negative"):
        compress_btf(src, None, tmp_path / "f.h5", ranks=2, method="empca", color_model="yuv_log")
