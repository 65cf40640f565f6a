"""The procedural BTF generator: closed forms, energy, HDR, shadowing, laziness and streaming."""

import numpy as np
import pytest
from cgstore.btfstore import sampling
from cgstore.btfstore.synthesis import generator, materials
from cgstore.formats import store
from cgstore.formats.blocks import iter_blocks


def flat_material(albedo=0.5, roughness=0.4, f0=0.04, size=2):
    shape = (size, size)
    return materials.Material(
        name="flat",
        height=np.zeros(shape),
        albedo=np.full(shape + (3,), albedo),
        roughness=np.full(shape, roughness),
        f0=np.full(shape + (3,), f0),
    )


def test_normal_incidence_closed_form():
    m = flat_material(albedo=0.6, roughness=0.3, f0=0.5)
    zenith = sampling.Sampling("zenith", np.zeros(1), np.zeros(1))
    value = generator.BTFRenderer(m, zenith, zenith).render()
    a2 = 0.3**4
    expected = 0.6 * (1 - 0.5) / np.pi + 0.5 / (4 * np.pi * a2)
    np.testing.assert_allclose(value, expected, rtol=1e-5)


def _hemisphere_grid(n_theta=90, n_phi=180):
    dt, dp = (np.pi / 2) / n_theta, 2 * np.pi / n_phi
    t = (np.arange(n_theta) + 0.5) * dt
    p = np.arange(n_phi) * dp - np.pi
    tt, pp = np.meshgrid(t, p, indexing="ij")
    weights = np.sin(tt) * dt * dp
    return sampling.Sampling("grid", tt.ravel(), pp.ravel()), weights.ravel()


@pytest.mark.parametrize("albedo, roughness, f0", [(0.8, 0.5, 0.04), (0.02, 0.4, 0.95)])
def test_directional_albedo_at_most_one(albedo, roughness, f0):
    views, w = _hemisphere_grid()
    lights = sampling.Sampling("l", np.radians([0.0, 40.0, 70.0]), np.zeros(3))
    value = generator.BTFRenderer(flat_material(albedo, roughness, f0), lights, views).render()
    brdf = value[:, :, 0, 0, 0] / np.cos(lights.theta)[:, None]  # stored value includes cos(l)
    rho = brdf @ (w * np.cos(views.theta))
    assert np.all(rho <= 1.0)
    assert np.all(rho > 0.5 * albedo * (1 - f0))  # the diffuse part alone gives ~albedo(1-f0)


def test_metal_is_hdr_and_stone_has_shadows():
    dome = sampling.dome1()
    metal = generator.BTFRenderer(materials.make_material("metal", 12, seed=3))
    values = metal.render()
    assert values.max() > 10.0  # specular highlights well above 1
    assert np.isfinite(values).all() and values.min() >= 0.0

    stone = materials.make_material("stone", 16, seed=2, amplitude=6.0)
    grazing = np.flatnonzero(np.isclose(dome.theta, np.radians(75.0)))[:6]
    lit = generator.BTFRenderer(stone, dome.subset(grazing), dome, shadows=False).render()
    shaded = generator.BTFRenderer(stone, dome.subset(grazing), dome).render()
    # shadowing and parallax make the ABRDF differ from the SVBRDF: texels lit by their local
    # normal come out black, and the mean under grazing light drops
    assert np.any((lit > 0.01) & (shaded == 0.0))
    assert shaded.mean() < 0.9 * lit.mean()
    hits = generator.view_hits(stone.height, dome.theta, dome.phi, generator.MARCH_STEP)
    own = np.arange(16 * 16).reshape(16, 16)
    assert np.array_equal(hits[0], own)  # the zenith camera sees each texel itself
    assert np.mean(hits[-1] != own) > 0.3  # a 75 deg camera sees other texels (parallax)


def test_all_classes_seeded_and_distinct():
    lights = sampling.ubo2003().subset([0, 10, 40])
    out = {}
    for kind in materials.MATERIAL_CLASSES:
        a = generator.BTFRenderer(materials.make_material(kind, 8, seed=5), lights, lights)
        b = generator.BTFRenderer(materials.make_material(kind, 8, seed=5), lights, lights)
        c = generator.BTFRenderer(materials.make_material(kind, 8, seed=6), lights, lights)
        out[kind] = a.render()
        assert np.array_equal(out[kind], b.render())
        assert not np.array_equal(out[kind], c.render())
    assert len({float(v.mean()) for v in out.values()}) == len(out)
    with pytest.raises(ValueError, match="unknown material class 'plastic'"):
        materials.make_material("plastic")


def test_lazy_dataset_streams_into_store(tmp_path):
    lights = sampling.ubo2003()
    m = materials.make_material("leather", (6, 5), seed=1)
    reference = generator.BTFRenderer(m, lights, lights).render()
    ds = generator.generated_btf(m, lights, lights, rows_per_block=2)
    assert ds.reflectance.data.numblocks == (1, 1, 1, 3, 1)
    np.testing.assert_array_equal(
        ds.reflectance[4:9, 7, 1, 2:5, 3].values, reference[4:9, 7, 1, 2:5, 3]
    )
    path = tmp_path / "gen.h5"
    generator.write_generated(path, "btf/leather", m, lights, lights, chunk_texels=2)
    blocks = list(iter_blocks(path, "btf/leather", "reflectance", "y", length=2))
    assert [b.start for b in blocks] == [0, 2, 4]
    np.testing.assert_array_equal(np.concatenate([b.data for b in blocks], axis=3), reference)
    opened = store.open_dataset(path, "btf/leather")
    assert opened.attrs["sampling"] == "UBO2003 (81)"
    np.testing.assert_allclose(opened.light_theta.values, lights.theta)
