"""UBO2003 (zip of JPEGs), ATRIUM (zip of HDR) and UTIA-style image folders."""

from __future__ import annotations

import zipfile

import cv2
import numpy as np
import pytest
from btf_bonn_fixtures import btf_dataset
from cgstore.formats import registry
from cgstore.formats.errors import FormatError
from cgstore.formats.readers.atrium import read_atrium, write_atrium
from cgstore.formats.readers.btf_image_folder import read_image_folder, write_image_folder
from cgstore.formats.readers.ubo2003 import read_ubo2003, write_ubo2003
from cgstore.formats.store import open_dataset, write_datasets

# (tl, pl, tv, pv) in degrees -> constant BGR colour of the 8 x 6 JPEG
ANGLES = [(0, 0, 30, 30), (15, 90, 30, 30), (0, 0, 0, 0), (15, 90, 0, 0)]


def colour(i: int) -> tuple[int, int, int]:
    return (20 + 40 * i, 128, 250 - 30 * i)  # B, G, R


DECODED: dict[int, np.ndarray] = {}  # OpenCV's own decoding of each JPEG (B, G, R)


def ubo2003_zip(path, angles=ANGLES, *, damaged=None, sizes=None):
    """Members named like the real archive: folder per view, index prefix, spaces."""
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("UBO2003/readme.txt", "not an image")
        for i, (tl, pl, tv, pv) in enumerate(angles):
            h, w = sizes[i] if sizes else (6, 8)
            img = np.zeros((h, w, 3), np.uint8) + np.array(colour(i), np.uint8)
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 100])
            DECODED[i] = cv2.imdecode(buf, cv2.IMREAD_COLOR)[3, 4].astype(float)
            name = f"UBO2003/MANYFILES/tv{tv:03d}_pv{pv:03d}/{i:05d} tl{tl:03d} pl{pl:03d} "
            name += f"tv{tv:03d} pv{pv:03d}.jpg"
            z.writestr(name, b"garbage" if damaged == i else buf.tobytes())
    return path


def srgb(v: float) -> float:
    c = v / 255.0
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def test_ubo2003_zip_is_parsed_by_pattern_and_linearised(tmp_path):
    path = ubo2003_zip(tmp_path / "UBO_TEST.zip")
    assert registry.detect(path).name == "ubo2003"
    ((name, ds),) = read_ubo2003(path).items()
    assert name == "btf/UBO_TEST"
    assert dict(ds.sizes) == {"light": 2, "view": 2, "channel": 3, "y": 6, "x": 8}
    np.testing.assert_allclose(np.degrees(ds.light_theta), [0, 15])
    np.testing.assert_allclose(np.degrees(ds.light_phi), [0, 90])
    np.testing.assert_allclose(np.degrees(ds.view_theta), [0, 30])
    assert ds.attrs["image_origin"] == "top-left" and ds.attrs["linearized_from"] == "srgb"
    assert ds.attrs["sampling"] == "UBO2003 (2)"
    refl = ds.reflectance.values
    for i, (tl, _, tv, _) in enumerate(ANGLES):
        b, g, r = DECODED[i]
        assert np.abs(DECODED[i] - colour(i)).max() < 4  # JPEG at quality 100
        got = refl[int(tl == 15), int(tv == 30), :, 3, 4]
        np.testing.assert_allclose(got, [srgb(r), srgb(g), srgb(b)], rtol=1e-6)
    raw = read_ubo2003(path, linearize=None)["btf/UBO_TEST"].reflectance.values
    np.testing.assert_allclose(raw[0, 0, 1], DECODED[2][1] / 255, rtol=1e-6)
    gamma = read_ubo2003(path, linearize=2.2)["btf/UBO_TEST"].reflectance.values
    np.testing.assert_allclose(gamma[0, 0, 1], (DECODED[2][1] / 255) ** 2.2, rtol=1e-5)


def test_ubo2003_errors(tmp_path):
    with pytest.raises(FormatError, match=r"1 of 4 \(light, view\) images are missing, e.g. tl 15"):
        read_ubo2003(ubo2003_zip(tmp_path / "a.zip", ANGLES[:3]))
    with pytest.raises(FormatError, match="both have tl pl tv pv = 0 0 30 30"):
        read_ubo2003(ubo2003_zip(tmp_path / "b.zip", ANGLES + [ANGLES[0]]))
    with zipfile.ZipFile(tmp_path / "c.zip", "w") as z:
        z.writestr("tl000 pl000 tv030.jpg", b"")
    with pytest.raises(FormatError, match="expected each of tl, pl, tv, pv once in the name"):
        read_ubo2003(tmp_path / "c.zip")
    ds = read_ubo2003(ubo2003_zip(tmp_path / "d.zip", damaged=3))["btf/d"]
    with pytest.raises(FormatError, match="cannot be decoded"):
        ds.reflectance.values  # noqa: B018
    sizes = [(6, 8), (6, 8), (6, 8), (5, 8)]
    ds = read_ubo2003(ubo2003_zip(tmp_path / "e.zip", sizes=sizes))["btf/e"]
    with pytest.raises(FormatError, match="is 8 x 5 with 3 channels, expected 8 x 6"):
        ds.reflectance.values  # noqa: B018
    (tmp_path / "f.zip").write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(FormatError, match="not a readable zip archive"):
        read_ubo2003(tmp_path / "f.zip")
    with pytest.raises(FormatError, match="linearize must be 'srgb', a gamma"):
        read_ubo2003(ubo2003_zip(tmp_path / "g.zip"), linearize="log")


def test_ubo2003_writer_round_trip(tmp_path):
    ds = btf_dataset(seed=3)
    smooth = ds.reflectance.astype(np.float32).mean(dim=("y", "x")) / 2000  # flat LDR images
    ds["reflectance"] = smooth.broadcast_like(ds.reflectance).transpose(*ds.reflectance.dims)
    write_ubo2003(tmp_path / "w.zip", {"x": ds}, quality=100)
    names = zipfile.ZipFile(tmp_path / "w.zip").namelist()
    assert "tl000 pl000 tv000 pv302.704.jpg" in names  # phi -1 rad -> 302.704 deg in [0, 360)
    back = read_ubo2003(tmp_path / "w.zip")["btf/w"]
    coded = lambda x: np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)  # noqa: E731
    err = np.abs(coded(back.reflectance.values) - coded(ds.reflectance.values))
    assert err.max() < 4 / 255  # 8-bit JPEG, YCbCr rounding


def test_atrium_round_trip_keeps_hdr(tmp_path):
    ds = btf_dataset(seed=1)
    path = tmp_path / "atrium.zip"
    write_atrium(path, {"x": ds})
    assert registry.detect(path).name == "atrium"
    back = read_atrium(path)["btf/atrium"]
    got, want = back.reflectance.values, ds.reflectance.values.astype(np.float32)
    assert got.max() > 1000
    rel = np.abs(got - want) / want.max(axis=2, keepdims=True)
    assert rel.max() < 1 / 128  # RGBE: 8-bit mantissas with a shared exponent
    # names carry degrees with 3 decimals: 0.001 deg = 1.7e-5 rad
    np.testing.assert_allclose(back.view_theta, ds.view_theta, atol=1e-5)


@pytest.mark.parametrize(("ext", "tol"), [(".exr", 0.0), (".png", 1e-4), (".hdr", 1 / 128)])
def test_image_folder_round_trips(tmp_path, ext, tol):
    ds = btf_dataset(seed=2)
    if ext == ".png":
        ds["reflectance"] = ds.reflectance.astype(np.float32) / 2000
    folder = tmp_path / "utia"
    write_image_folder(folder, {"x": ds}, ext=ext)
    assert (folder / f"tl000_pl000_tv000_pv302.704{ext}").exists()
    assert registry.detect(folder).name == "btf_images"
    back = read_image_folder(folder)["btf/utia"]
    got, want = back.reflectance.values, ds.reflectance.values.astype(np.float32)
    rel = np.abs(got - want) / want.max(axis=2, keepdims=True)
    assert rel.max() <= tol
    with pytest.raises(Exception, match="already exists"):
        write_image_folder(folder, {"x": ds}, ext=ext)
    write_image_folder(folder, {"x": ds}, ext=ext, overwrite=True)
    assert len(list(folder.iterdir())) == 2 * 3


def test_image_folder_into_a_store(tmp_path):
    ds = btf_dataset(seed=4)
    write_image_folder(tmp_path / "f", {"x": ds}, ext=".exr")
    read = registry.read(tmp_path / "f")
    write_datasets(tmp_path / "s.h5", read)
    stored = open_dataset(tmp_path / "s.h5", "btf/f")
    np.testing.assert_array_equal(stored.reflectance.values, ds.reflectance.values)
    with pytest.raises(FormatError, match="expected a folder"):
        read_image_folder(tmp_path / "s.h5")
    with pytest.raises(FormatError, match="ext must be .png, .exr or .hdr"):
        write_image_folder(tmp_path / "g", {"x": ds}, ext=".gif")
    assert not (tmp_path / "g").exists()
