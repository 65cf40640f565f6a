"""Damaged files found by the fuzz corpus (issue 13): each gets one line naming file and place."""

from __future__ import annotations

import struct
import zipfile
import zlib

import h5py
import numpy as np
import pytest
from cgstore.formats import boundary, registry, store
from cgstore.formats.errors import (
    CgstoreError,
    DamagedFileError,
    FormatError,
    RefusedContentError,
    SchemaError,
)
from cgstore.formats.samples import sample_btf, sample_btf_factors
from cgstore.tools.cli import main


def _one_line_error(capsys, argv, *needles):
    """Run the CLI; it must exit 1 with one ``cgstore: error:`` line holding every needle."""
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("cgstore: error: "), err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


@pytest.mark.parametrize(
    ("exc", "cls"),
    [
        (OSError("filter returned failure"), DamagedFileError),
        (RuntimeError("Object visitation failed"), DamagedFileError),
        (KeyError("x"), DamagedFileError),
        (ValueError("bad"), DamagedFileError),
        (zipfile.BadZipFile("Bad CRC-32"), DamagedFileError),
        (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), DamagedFileError),
        (struct.error("unpack requires a buffer"), DamagedFileError),
        (EOFError("eof"), DamagedFileError),
        (zlib.error("Error -3"), DamagedFileError),
        (MemoryError(), RefusedContentError),
        (TypeError("odd"), FormatError),
    ],
)
def test_every_third_party_exception_becomes_a_format_error(exc, cls):
    with pytest.raises(cls) as info:
        with boundary.reading("in.dat", "reading it as 'x'"):
            raise exc
    assert str(info.value).startswith("in.dat: reading it as 'x' ")
    assert "\n" not in str(info.value)
    assert info.value.__cause__ is exc  # --debug shows the original


def test_cgstore_errors_pass_the_boundary_unchanged():
    err = SchemaError("a.h5: bad")
    with pytest.raises(SchemaError) as info, boundary.reading("a.h5"):
        raise err
    assert info.value is err


def test_a_reader_that_raises_a_library_error_is_translated_at_the_registry(tmp_path):
    from cgstore.formats.registry import FileFormat

    def explode(path, **_):
        raise struct.error("unpack requires a buffer of 4 bytes")

    fmt = FileFormat("explodes_for_test", "test only", read=explode)
    registry._FORMATS[fmt.name] = fmt
    try:
        p = tmp_path / "x.bin"
        p.write_bytes(b"\0")
        with pytest.raises(DamagedFileError, match=r"x.bin: reading it as 'explodes_for_test'"):
            registry.read(p, "explodes_for_test")
    finally:
        del registry._FORMATS[fmt.name]


def test_truncated_store_one_line(tmp_path, capsys, sample_store):
    bad = tmp_path / "cut.h5"
    bad.write_bytes(sample_store.read_bytes()[: sample_store.stat().st_size // 2])
    _one_line_error(capsys, ["convert", str(bad), str(tmp_path / "o.h5")], str(bad))


def test_damaged_hdf5_group_tree_in_the_generic_reader(tmp_path, capsys):
    plain = sample_btf(n_dirs=4, size=8)
    plain.attrs = {k: v for k, v in plain.attrs.items() if not k.startswith("cgstore")}
    p = tmp_path / "plain.nc"
    plain.to_netcdf(p, engine="h5netcdf")
    data = bytearray(p.read_bytes())
    data[1742:1744] = b"\xff\xff"  # an object header: checksum fails in visititems
    p.write_bytes(bytes(data))
    _one_line_error(capsys, ["convert", str(p), str(tmp_path / "o.h5"), "--option", "kind=btf"])


def test_flipped_bit_in_a_gzip_chunk_names_variable_and_block(tmp_path, capsys):
    ds = sample_btf(n_dirs=6, size=64)
    src = tmp_path / "src.h5"
    store.write_datasets(src, {"btf/s": ds}, chunks={"light": 1, "view": 1, "y": 32, "x": 32})
    with h5py.File(src, "r") as f:
        info = f["btf/s/reflectance"].id.get_chunk_info(5)
    data = bytearray(src.read_bytes())
    middle = info.byte_offset + info.size // 2
    for k in range(8):
        data[middle + k] ^= 0xFF
    src.write_bytes(bytes(data))
    err = _one_line_error(
        capsys, ["convert", str(src), str(tmp_path / "o.h5")], str(src), "'reflectance'", "block"
    )
    assert "damaged" in err


def test_ubo2003_first_member_with_a_bad_crc(tmp_path, capsys):
    src = tmp_path / "m.zip"
    registry.write(src, {"btf/m": sample_btf(n_dirs=3, size=8)}, "ubo2003")
    with zipfile.ZipFile(src) as z:
        first = z.infolist()[0]
    data = bytearray(src.read_bytes())
    start = first.header_offset + 30 + len(first.filename.encode()) + len(first.extra)
    data[start + first.compress_size // 2] ^= 0x55  # stored member: the CRC no longer matches
    src.write_bytes(bytes(data))
    with pytest.raises(DamagedFileError, match="member .* cannot be read"):
        registry.read(src)
    _one_line_error(capsys, ["convert", str(src), str(tmp_path / "o.h5")], str(src))


@pytest.mark.parametrize("rank", [0, -1, 2**31 - 1])
def test_corrupt_factor_rank_is_refused_by_validate_inspect_and_convert(tmp_path, capsys, rank):
    src = tmp_path / "f.h5"
    store.write_datasets(src, {"btf_factors/f": sample_btf_factors(sample_btf(size=8), rank=4)})
    with h5py.File(src, "a") as f:
        f["btf_factors/f/rank"][1] = rank
    needles = ("'rank'", "outside 1..4", str(rank))
    _one_line_error(capsys, ["validate", str(src)], *needles)
    _one_line_error(capsys, ["convert", str(src), str(tmp_path / "o.h5")], *needles)
    _one_line_error(capsys, ["btf", "decode", str(src), str(tmp_path / "d.h5")], *needles)
    with pytest.raises(SchemaError, match="outside 1..4"):
        store.open_dataset(src)


def test_basis_sample_rows_are_bounded_by_the_row_dimension(tmp_path):
    from cgstore.formats.samples import sample_btf_basis
    from cgstore.formats.schemas import btf_basis

    basis = sample_btf_basis(sample_btf_factors(sample_btf(size=8), rank=4))
    basis["sample_row"] = ("sample", np.array([0, basis.sizes["row"]], np.int64))
    with pytest.raises(SchemaError, match=r"'sample_row'.*outside 0..\d+"):
        btf_basis_validate(basis, btf_basis)


def btf_basis_validate(ds, module):
    from cgstore.formats.schemas import validate

    validate(ds, module.SCHEMA)


# --------------------------------------------------------------------------- Bonn BDI padding


def _bdi(tmp_path, *, height=5, width=4, scan_lines=2):
    from cgstore.formats.readers._bonn_bdi import _layout
    from cgstore.formats.readers._bonn_io import BinaryReader

    ds = sample_btf(n_dirs=3, size=8).isel(y=slice(0, height), x=slice(0, width))
    path = tmp_path / "m.bdi"
    with open(path, "wb") as fh:
        from cgstore.formats.readers._bonn_bdi import write_bdi

        write_bdi(fh, ds, path, scan_lines=scan_lines)
    with open(path, "rb") as fh:
        r = BinaryReader(fh, path)
        r.fh.seek(len("!BDIF06R2!"))
        layout = _layout(r)
    return ds, path, layout


def _resize_last_chunk(path, layout, n_abrdfs):
    """Rewrite the last chunk of ``path`` to hold ``n_abrdfs`` ABRDFs (zeros appended)."""
    data = bytearray(path.read_bytes())
    size_at = int(layout["offsets"][-1]) - 4
    old = struct.unpack_from("<I", data, size_at)[0]
    new = n_abrdfs * layout["abrdf"] * 2
    body = bytes(data[size_at + 4 : size_at + 4 + min(old, new)]).ljust(new, b"\0")
    path.write_bytes(bytes(data[:size_at]) + struct.pack("<I", new) + body)


def test_bdi_last_chunk_padded_to_full_scan_lines_is_read(tmp_path):
    ds, path, layout = _bdi(tmp_path)  # 5 rows in chunks of 2: the last holds 1 row
    _resize_last_chunk(path, layout, layout["per_chunk"])  # the btflib writer's padding
    out = next(iter(registry.read(path).values()))
    np.testing.assert_array_equal(out.reflectance.values, ds.reflectance.values.astype(np.float16))


def test_bdi_last_chunk_too_short_is_still_refused(tmp_path):
    ds, path, layout = _bdi(tmp_path)
    _resize_last_chunk(path, layout, 2)  # 2 of the 4 ABRDFs of the last row
    with pytest.raises(FormatError, match=r"chunk 2 size|truncated"):
        registry.read(path)


def test_cgstore_error_is_the_base_of_the_new_classes():
    for cls in (DamagedFileError, RefusedContentError):
        assert issubclass(cls, FormatError) and issubclass(cls, CgstoreError)


@pytest.mark.parametrize(
    ("label", "problem"), [("G\udce9", "is not valid Unicode"), ("G\0x", "holds a NUL")]
)
def test_text_that_hdf5_cannot_store_is_refused_naming_the_variable(tmp_path, label, problem):
    # a reader that decodes damaged bytes (surrogateescape, NUL bytes) hands such text on
    ds = sample_btf(n_dirs=2, size=4).assign_coords(channel=["R", label, "B"])
    with pytest.raises(SchemaError, match=f"variable 'channel': text .* {problem}"):
        store.write_datasets(tmp_path / "o.h5", {"btf/s": ds})
    ds = sample_btf(n_dirs=2, size=4).assign_attrs(device=label)
    with pytest.raises(SchemaError, match=f"attribute 'device': text .* {problem}"):
        store.write_datasets(tmp_path / "o.h5", {"btf/s": ds})
    assert not (tmp_path / "o.h5").exists()
