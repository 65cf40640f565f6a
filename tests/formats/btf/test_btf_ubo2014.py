"""Bonn BTF files: hand-built bytes, round trips through cgstore's writers, corrupt files."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import xarray as xr
from btf_bonn_fixtures import (
    btf_dataset,
    dome1_angles,
    factors_dataset,
    halfs,
    meta_v1,
    meta_v4,
    sampling,
    svd_record,
    write,
)
from cgstore.formats import registry
from cgstore.formats.errors import CgstoreError, FormatError
from cgstore.formats.readers.ubo2014 import read_ubo2014, write_ubo2014
from cgstore.formats.store import open_dataset, write_datasets
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

VIEWS = [(0.0, 0.0), (0.5, 1.0)]  # 2 views
LIGHTS = [(0.25, -1.0), (0.75, 2.0), (1.0, 3.0)]  # 3 lights: nLights != nViews


def u_file(c: int) -> np.ndarray:
    """Bonn row v * 3 + l holds (10 v + l + 1) / 16 + c (exact halfs)."""
    return np.array([[(10 * v + l + 1) / 16 + c] for v in range(2) for l in range(3)])


def minimal_dfmf(**overrides) -> bytes:
    """A DFMF: meta v1, 2 views x 3 lights, 2 x 1 texels, RGB colour model, k = 1 per channel."""
    sig = overrides.get("signature", b"!DFMF08FCR")
    meta = overrides.get("meta", meta_v1())
    head = sig + meta + sampling(VIEWS, LIGHTS) + struct.pack("<II", 2, 1)  # width 2, height 1
    head += struct.pack("<I", 0)  # no rotations (signature ends in R)
    head += struct.pack("<Ii", 1, overrides.get("model", 0))  # max components, colour model
    head += struct.pack("<3f", 0, 0, 0) + np.eye(3, dtype="<f4").tobytes()
    body = b""
    for c in range(3):
        sv = overrides.get("sv", [[1.0], [-0.5]])  # S*V = 2 * (0.5, -0.25)
        body += svd_record([2.0], u_file(c), sv)
    return head + body


def test_hand_built_dfmf_decodes_as_spelled_out(tmp_path):
    data = minimal_dfmf()
    # 10 signature + 264 meta + 76 sampling + 8 extent + 4 rotations + 56 DFMF header
    # + 3 channels x (13 record header + 2 x (1 + 6 + 2) halfs)
    assert len(data) == 10 + 264 + 76 + 8 + 4 + 56 + 3 * (13 + 18) == 511
    path = write(tmp_path / "tiny.btf", data)
    assert registry.detect(path).name == "ubo2014"
    ((name, ds),) = read_ubo2014(path).items()
    assert name == "btf/tiny"
    assert ds.attrs["cgstore_kind"] == "btf_factors"
    assert dict(ds.sizes) == {
        "group": 3, "row": 6, "component": 1, "y": 1, "x": 2,
        "light": 3, "view": 2, "channel": 3,
    }  # fmt: skip
    np.testing.assert_allclose(ds.light_theta, [0.25, 0.75, 1.0])
    np.testing.assert_allclose(ds.view_phi, [0.0, 1.0])
    assert ds.attrs["bonn_measurement_setup"] == "dome"
    assert ds.attrs["color_space"] == "linear_rgb" and ds.attrs["channels_per_group"] == 1
    for c in range(3):
        for light in range(3):
            for view in range(2):
                # schema row light * nViews + view  <-  Bonn row view * nLights + light
                assert ds.U.values[c, light * 2 + view, 0] == (10 * view + light + 1) / 16 + c
    np.testing.assert_array_equal(ds.S.values, 2.0)
    np.testing.assert_array_equal(ds.V.values[:, 0, 0, :], [[0.5, -0.25]] * 3)
    np.testing.assert_array_equal(ds["rank"].values, [1, 1, 1])
    assert type(ds.V.data).__module__.startswith("dask")  # V is read from the file on demand


def test_zero_singular_value_falls_back_to_the_column_norm(tmp_path):
    data = bytearray(minimal_dfmf())
    first_s = 10 + 264 + 76 + 8 + 4 + 56 + 13
    assert data[first_s : first_s + 2] == halfs([2.0])
    data[first_s : first_s + 2] = halfs([0.0])  # S = 0 while S*V = (1, -0.5)
    ds = read_ubo2014(write(tmp_path / "z.btf", bytes(data)))["btf/z"]
    assert ds.S.values[0, 0] == pytest.approx(np.hypot(1.0, 0.5))
    sv = ds.S.values[0, 0] * ds.V.values[0, 0, 0].astype(np.float64)
    np.testing.assert_allclose(sv, [1.0, -0.5], rtol=1e-6)  # Bonn's U (S*V)^T is kept


def test_dfmf_bottom_left_origin_flips_rows(tmp_path):
    ds = factors_dataset(height=4, width=3)
    path = tmp_path / "a.btf"
    write_ubo2014(path, {"x": ds})
    top = read_ubo2014(path)["btf/a"]
    bottom = read_ubo2014(path, image_origin="bottom-left")["btf/a"]
    assert bottom.attrs["image_origin"] == "bottom-left"
    np.testing.assert_array_equal(bottom.V.values, top.V.values[:, :, ::-1, :])
    write_ubo2014(tmp_path / "b.btf", {"x": bottom})
    assert (tmp_path / "b.btf").read_bytes() == path.read_bytes()
    with pytest.raises(FormatError, match="image_origin must be one of top-left, bottom-left"):
        read_ubo2014(path, image_origin="centre")


@pytest.mark.parametrize("model", ["rgb", "yuv", "ycocg", "ylog_uv", "ylog_ulog_vlog", "yuv_log"])
def test_dfmf_written_by_cgstore_round_trips_exactly_in_half_precision(tmp_path, model):
    ds = factors_dataset(model=model, bonn_rotations="[[[1,0,0],[0,1,0],[0,0,1]]]")
    path = tmp_path / "m.btf"
    registry.write(path, {"btf/m": ds})
    back = read_ubo2014(path)["btf/m"]
    assert back.attrs["color_model"] == ds.attrs["color_model"]
    assert back.attrs["bonn_rotations"] == "[[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]]"
    np.testing.assert_array_equal(back.U.values, ds.U.values)  # float16 both, exact
    np.testing.assert_array_equal(back["rank"].values, [3, 2, 2])
    sv_written = (ds.S.values[..., None, None] * ds.V.values).astype(np.float16)
    sv_read = (back.S.values[..., None, None].astype(np.float64) * back.V.values).astype(np.float16)
    np.testing.assert_array_equal(sv_read, sv_written)
    np.testing.assert_array_equal(back.S.values, ds.S.values.astype(np.float16))
    # and the file itself: read -> write gives the same bytes
    write_ubo2014(tmp_path / "again.btf", {"btf/m": back})
    assert (tmp_path / "again.btf").read_bytes() == path.read_bytes()


def test_dfmf_with_the_real_dome1_sampling_through_a_store(tmp_path):
    theta, phi = dome1_angles()
    ds = factors_dataset(151, 151, 2, 3, (2, 1, 1), angles=(theta, phi))
    path = tmp_path / "dome.btf"
    write_ubo2014(path, {"x": ds})
    back = read_ubo2014(path)["btf/dome"]
    assert back.attrs["sampling"] == "Dome I (151)"
    np.testing.assert_array_equal(back.light_theta.values, theta.astype(np.float32))
    np.testing.assert_array_equal(back.view_phi.values, phi.astype(np.float32))
    store = tmp_path / "s.h5"
    write_datasets(store, {"btf/dome": back})
    reopened = open_dataset(store, "btf/dome", decode=False)
    np.testing.assert_array_equal(reopened.U.values, back.U.values)
    write_ubo2014(tmp_path / "out.btf", {"x": reopened})
    assert (tmp_path / "out.btf").read_bytes() == path.read_bytes()


def test_pca_colour_model_is_written_with_its_mean_and_matrix(tmp_path):
    from cgstore.formats.color_models import color_model_from_config, get_color_model

    q = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0].astype(np.float32)
    model = get_color_model("pca", mean=[0.1, 0.2, 0.3], matrix=q.astype(np.float64).tolist())
    ds = factors_dataset().assign_attrs(color_model=model.to_json(), color_space="yuv")
    write_ubo2014(tmp_path / "p.btf", {"x": ds})
    raw = (tmp_path / "p.btf").read_bytes()
    back = read_ubo2014(tmp_path / "p.btf")["btf/p"]
    assert back.attrs["bonn_color_model"] == 3
    back_model = color_model_from_config(back.attrs["color_model"])
    assert back_model.name == "pca"
    np.testing.assert_array_equal(np.float32(back_model.mean), np.float32([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(np.asarray(back_model.matrix, np.float32), q)
    assert q.astype("<f4").tobytes() in raw


def test_fmf_round_trip_and_log_range_reduction(tmp_path):
    ds = factors_dataset(ranks=(4,), cpg=3, model="rgb_log")
    path = tmp_path / "f.btf"
    write_ubo2014(path, {"x": ds})
    assert path.read_bytes().startswith(b"!FMF12FCER")
    back = read_ubo2014(path)["btf/f"]
    assert back.attrs["channels_per_group"] == 3
    assert back.attrs["color_model"] == '{"name": "rgb_log", "eps": 1e-05}'
    np.testing.assert_array_equal(back.U.values, ds.U.values)
    write_ubo2014(tmp_path / "g.btf", {"x": back})
    assert (tmp_path / "g.btf").read_bytes() == path.read_bytes()
    with pytest.raises(FormatError, match="FMF stores linear values or log"):
        write_ubo2014(tmp_path / "h.btf", {"x": ds.assign_attrs(color_model='{"name":"yuv"}')})


def test_hand_built_fmf06_without_version_byte_or_rotations(tmp_path):
    # !FMF06FC: common header without rotations, then u32 components and one record;
    # row = (view * nLights + light) * 3 + channel
    u = np.arange(18, dtype=np.float64).reshape(18, 1) / 8
    data = b"!FMF06FC" + meta_v4(["R", "G", "B"]) + sampling(VIEWS, LIGHTS)
    data += struct.pack("<II", 2, 1) + struct.pack("<I", 1)
    data += svd_record([4.0], u, [[2.0], [4.0]])
    ds = read_ubo2014(write(tmp_path / "f6.btf", data))["btf/f6"]
    assert ds.attrs["bonn_cosine_flag"] == 1 and ds.attrs["bonn_xml"] == "<m/>"
    for light in range(3):
        for view in range(2):
            for c in range(3):
                row = (light * 2 + view) * 3 + c
                assert ds.U.values[0, row, 0] == ((view * 3 + light) * 3 + c) / 8
    np.testing.assert_array_equal(ds.V.values[0, 0, 0], [0.5, 1.0])
    assert ds.S.values[0, 0] == 4.0


def _pvf_slot(v: int) -> tuple[bytes, np.ndarray, np.ndarray, np.ndarray]:
    dim = 3 * 3  # channels x lights, index channel + 3 * light
    mean = np.arange(dim) / 4 + v
    comps = np.arange(dim, dtype=np.float64).reshape(dim, 1) / 16 - v
    weights = np.array([[3.0], [4.0]])  # 2 texels, norm 5
    rec = struct.pack("<BIII", 2, 1, 2, dim) + halfs([7.0]) + halfs(mean) + halfs(comps)
    return rec + halfs(weights), mean, comps, weights


@pytest.mark.parametrize("legacy", [False, True])
def test_hand_built_pvf_reconstructs_per_view(tmp_path, legacy):
    slots = [_pvf_slot(v) for v in range(2)]
    if legacy:
        data = b"!PVF06FC" + struct.pack("<iIIII", 301074, 1, 2, 1, 2) + sampling(VIEWS, LIGHTS)
    else:
        data = b"!PVF06FCR" + meta_v1() + sampling(VIEWS, LIGHTS) + struct.pack("<III", 2, 1, 0)
        data += struct.pack("<II", 1, 2)
    data += b"".join(s[0] for s in slots)
    ds = read_ubo2014(write(tmp_path / "p.btf", data))["btf/p"]
    assert dict(ds.sizes)["component"] == 2 and ds.attrs["channels_per_group"] == 3
    B = np.einsum("rk,k,kyx->ryx", ds.U.values[0], ds.S.values[0], ds.V.values[0])
    B += ds["mean"].values[0][:, None, None]
    for light in range(3):
        for view in range(2):
            _, mean, comps, weights = slots[view]
            for c in range(3):
                i = c + 3 * light
                expected = weights[:, 0] * comps[i, 0] + mean[i]
                np.testing.assert_allclose(B[(light * 2 + view) * 3 + c, 0], expected, atol=1e-6)


def minimal_bdi(mask=(1, 0, 1, 1), chunk_sizes=None) -> tuple[bytes, np.ndarray]:
    """BDI: 1 view x 2 lights x RGB, 2 x 2 texels, 1 scan line per chunk, sparse mask."""
    data = b"!BDIF06R2!" + meta_v1() + sampling([(0.0, 0.0)], LIGHTS[:2])
    data += struct.pack("<IIIB", 2, 2, 1, 2)  # width, height, lines per chunk, compression
    data += bytes(mask) + struct.pack("<I", 0)  # mask (y * width + x), no rotations
    stored = [i for i in range(4) if mask[i]]
    abrdfs = np.array([[100 * i + 10 * l + c for l in range(2) for c in range(3)] for i in stored])
    # chunks of width x 1 = 2 ABRDFs: (texels 0, 2) and (texel 3)
    groups = [abrdfs[:2], abrdfs[2:]]
    for g, block in enumerate(groups):
        size = block.size * 2 if chunk_sizes is None else chunk_sizes[g]
        data += struct.pack("<I", size) + halfs(block)
    return data, abrdfs


def test_hand_built_sparse_bdi_is_a_lazy_btf_with_nan_for_missing(tmp_path):
    data, _ = minimal_bdi()
    ds = read_ubo2014(write(tmp_path / "b.bdi", data))["btf/b"]
    assert ds.attrs["cgstore_kind"] == "btf" and ds.reflectance.dtype == np.float16
    assert ds.attrs["bonn_missing_abrdfs"] == 1
    refl = ds.reflectance.values  # (light, view, channel, y, x)
    for texel, (y, x) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        for light in range(2):
            for c in range(3):
                value = refl[light, 0, c, y, x]
                if texel == 1:
                    assert np.isnan(value)
                else:
                    assert value == 100 * texel + 10 * light + c
    zero = read_ubo2014(tmp_path / "b.bdi", fill=0.0)["btf/b"].reflectance.values
    assert zero[0, 0, 0, 0, 1] == 0.0


def test_bdi_round_trip_keeps_hdr_values(tmp_path):
    ds = btf_dataset()
    assert float(ds.reflectance.max()) > 1000
    path = tmp_path / "h.bdi"
    write_ubo2014(path, {"x": ds})
    back = read_ubo2014(path)["btf/h"]
    xr.testing.assert_equal(back.reflectance.compute(), ds.reflectance)
    flipped = read_ubo2014(path, image_origin="bottom-left")["btf/h"]
    np.testing.assert_array_equal(flipped.reflectance.values, ds.reflectance.values[..., ::-1, :])
    write_ubo2014(tmp_path / "h2.bdi", {"x": flipped})
    assert (tmp_path / "h2.bdi").read_bytes() == path.read_bytes()


def test_hdr_factors_are_not_clamped(tmp_path):
    data = minimal_dfmf(sv=[[4000.0], [-0.001]])
    ds = read_ubo2014(write(tmp_path / "hdr.btf", data))["btf/hdr"]
    B = ds.U.values[0, :, 0].astype(np.float64)[:, None] * ds.S.values[0, 0] * ds.V.values[0, 0, 0]
    assert B.max() > 1000
    np.testing.assert_allclose(B[:, 0], u_file(0)[[0, 3, 1, 4, 2, 5], 0] * 4000.0, rtol=1e-6)


# --------------------------------------------------------------------------- corrupt files

CORRUPT = [
    ("unknown signature", lambda d: b"!XYZ06FCR!" + d[10:], r"unknown Bonn BTF signature"),
    (
        "wrong meta size",
        lambda d: d[:10] + struct.pack("<I", 268) + d[14:],
        r"field 'meta-data size' at byte 10: says 268 bytes but the version-1 fields take 264",
    ),
    (
        "meta size beyond the file",
        lambda d: d[:10] + struct.pack("<I", 10**9) + d[14:],
        r"'meta-data size' at byte 10: the block claims 1000000000 bytes",
    ),
    ("truncated U", lambda d: d[:470], r"field 'channel 1 \(G\) U' at byte 464: needs 12 bytes"),
    (
        "huge view count",
        lambda d: d[:274] + struct.pack("<I", 0xFFFFFFFF) + d[278:],
        r"field 'view directions' at byte 278: needs 51539607540 bytes",
    ),
    ("NaN halves", None, r"channel 0 \(R\) variable 'S\*V': 1 of 2 values are NaN or Inf"),
    ("k > rows", None, r"k = 7 exceeds min\(rows, columns\) = min\(6, 2\)"),
    ("unknown colour model", None, r"field 'colour model': unsupported Bonn colour model 2"),
    ("wrong rows", None, r"the factor matrices are 5 x 2, expected lights x views = 6 rows"),
]


def _corrupt(name: str, base: bytes) -> bytes:
    if name == "NaN halves":
        return minimal_dfmf(sv=[[np.nan], [1.0]])
    if name == "unknown colour model":
        return minimal_dfmf(model=2)
    start = 10 + 264 + 76 + 8 + 4 + 56  # first channel record
    if name == "k > rows":
        return base[:start] + struct.pack("<BIII", 2, 7, 6, 2) + base[start + 13 :]
    if name == "wrong rows":
        return base[:start] + struct.pack("<BIII", 2, 1, 5, 2) + base[start + 13 :]
    raise AssertionError(name)


@pytest.mark.parametrize(("name", "mutate", "message"), CORRUPT, ids=[c[0] for c in CORRUPT])
def test_corrupt_dfmf_raises_a_format_error_naming_the_field(tmp_path, name, mutate, message):
    base = minimal_dfmf()
    data = mutate(base) if mutate else _corrupt(name, base)
    path = write(tmp_path / "bad.btf", data)
    with pytest.raises(FormatError, match=message) as info:
        read_ubo2014(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"chunk_sizes": (24, 13)}, r"'chunk 1 size' at byte \d+: is 13, expected 12"),
        ({"full_mask": True}, r"4 ABRDFs of 6 halfs in 2 chunks need 56 bytes but only 44"),
    ],
)
def test_corrupt_bdi(tmp_path, kwargs, message):
    full = kwargs.pop("full_mask", False)
    data, _ = minimal_bdi(**kwargs)
    if full:  # the mask claims 4 ABRDFs, the chunks hold 3
        offset = 10 + 264 + 32 + 13
        data = data[:offset] + b"\x01" * 4 + data[offset + 4 :]
    with pytest.raises(FormatError, match=message):
        read_ubo2014(write(tmp_path / "bad.bdi", data))


def test_bdi_nan_halves_raise_when_read(tmp_path):
    data, _ = minimal_bdi()
    data = data[:-2] + halfs([np.nan])
    ds = read_ubo2014(write(tmp_path / "n.bdi", data))["btf/n"]
    with pytest.raises(FormatError, match=r"variable 'reflectance' rows 0..1: 1 halfs are NaN"):
        ds.reflectance.values  # noqa: B018


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    position=st.integers(0, 510),
    byte=st.integers(0, 255),
    cut=st.integers(0, 511),
)
def test_damaged_files_never_crash(tmp_path, position, byte, cut):
    data = bytearray(minimal_dfmf())
    data[position] = byte
    path = write(tmp_path / "fuzz.btf", bytes(data[:cut] if cut < 200 else data))
    try:
        ds = read_ubo2014(path)["btf/fuzz"]
    except CgstoreError:
        return
    assert ds.attrs["cgstore_kind"] == "btf_factors"


def test_writer_errors(tmp_path):
    ds = factors_dataset()
    with pytest.raises(FormatError, match="a Bonn BTF file holds one BTF; got 2 datasets"):
        write_ubo2014(tmp_path / "x.btf", {"a": ds, "b": ds})
    with pytest.raises(FormatError, match="DFMF stores one factorisation per channel"):
        write_ubo2014(tmp_path / "x.btf", {"a": factors_dataset(ranks=(2,), cpg=3)}, layout="dfmf")
    with pytest.raises(FormatError, match="Bonn tools assume eps = 1e-05"):
        odd = ds.assign_attrs(color_model='{"name": "yuv_log", "eps": 0.001}')
        write_ubo2014(tmp_path / "x.btf", {"a": odd})
    big = ds.assign(S=ds.S * 1e4)
    with pytest.raises(FormatError, match="not finite in 16-bit floats.*write with scalar_size=4"):
        write_ubo2014(tmp_path / "x.btf", {"a": big})
    write_ubo2014(tmp_path / "x.btf", {"a": big}, scalar_size=4)
    back = read_ubo2014(tmp_path / "x.btf")["btf/x"]
    np.testing.assert_allclose(back.S.values, big.S.values, rtol=1e-7)
    assert not (tmp_path / "y.btf").exists()
    with pytest.raises(FormatError, match="hold NaN/Inf"):
        bad = btf_dataset()
        bad["reflectance"][0, 0, 0, 0, 0] = np.nan
        write_ubo2014(tmp_path / "y.bdi", {"a": bad})
    assert not (tmp_path / "y.bdi").exists()  # atomic: nothing left behind


def test_cli_convert_dfmf_to_a_store_and_back(tmp_path, capsys):
    from cgstore.tools.cli import main

    src = tmp_path / "mat.btf"
    write_ubo2014(src, {"x": factors_dataset()})
    assert main(["convert", str(src), str(tmp_path / "s.h5")]) == 0
    stored = open_dataset(tmp_path / "s.h5", "btf/mat", decode=False)
    assert stored.attrs["cgstore_kind"] == "btf_factors"
    assert main(["convert", str(tmp_path / "s.h5"), str(tmp_path / "back.btf")]) == 0
    assert (tmp_path / "back.btf").read_bytes() == src.read_bytes()
    bdi = tmp_path / "b.bdi"
    write_ubo2014(bdi, {"x": btf_dataset()})
    args = ["convert", str(bdi), str(tmp_path / "b.h5"), "--option", "image_origin=bottom-left"]
    assert main(args) == 0
    flipped = open_dataset(tmp_path / "b.h5", "btf/b")
    np.testing.assert_array_equal(
        flipped.reflectance.values, btf_dataset().reflectance.values[..., ::-1, :]
    )
    capsys.readouterr()


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(position=st.integers(0, 400), byte=st.integers(0, 255), cut=st.integers(0, 420))
def test_damaged_bdi_files_never_crash(tmp_path, position, byte, cut):
    data = bytearray(minimal_bdi()[0])
    data[min(position, len(data) - 1)] = byte
    path = write(tmp_path / "fuzz.bdi", bytes(data[:cut] if cut < 300 else data))
    try:
        ds = read_ubo2014(path)["btf/fuzz"]
        ds.reflectance.values  # noqa: B018
    except CgstoreError:
        return


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n_lights=st.integers(1, 5),
    n_views=st.integers(1, 5),
    height=st.integers(1, 4),
    width=st.integers(1, 4),
    data=st.data(),
)
def test_dfmf_round_trip_property(tmp_path, n_lights, n_views, height, width, data):
    limit = min(n_lights * n_views, height * width)
    ranks = tuple(data.draw(st.integers(1, limit)) for _ in range(3))
    ds = factors_dataset(n_lights, n_views, height, width, ranks, seed=n_lights + 7 * width)
    path = tmp_path / "p.btf"
    write_ubo2014(path, {"x": ds}, overwrite=True)
    back = read_ubo2014(path)["btf/p"]
    np.testing.assert_array_equal(back.U.values, ds.U.values)
    np.testing.assert_array_equal(back["rank"].values, ranks)
    write_ubo2014(tmp_path / "q.btf", {"x": back}, overwrite=True)
    assert (tmp_path / "q.btf").read_bytes() == path.read_bytes()


def test_multispectral_dfmf_keeps_its_channel_names(tmp_path):
    ds = factors_dataset(ranks=(2, 2, 1, 1, 1), model="rgb")
    assert list(ds.channel.values) == ["L0", "L1", "L2", "L3", "L4"]
    write_ubo2014(tmp_path / "ms.btf", {"x": ds})
    back = read_ubo2014(tmp_path / "ms.btf")["btf/ms"]
    assert list(back.channel.values) == ["L0", "L1", "L2", "L3", "L4"]
    assert back.attrs["color_space"] == "spectral"  # more than 3 channels
    np.testing.assert_array_equal(back.U.values, ds.U.values)
    with pytest.raises(FormatError, match=r"model 11 \(yuv_log\) needs 3 channels, the file has 5"):
        raw = bytearray((tmp_path / "ms.btf").read_bytes())
        from cgstore.formats.readers._bonn_io import common_header_bytes, header_from_dataset

        at = len(common_header_bytes(header_from_dataset(ds, "!DFMF08FCR")))
        assert raw[at : at + 8] == struct.pack("<Ii", 2, 0)  # max components, colour model 0
        raw[at + 4 : at + 8] = struct.pack("<i", 11)
        read_ubo2014(write(tmp_path / "bad.btf", bytes(raw)))
