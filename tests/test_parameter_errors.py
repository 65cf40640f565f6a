"""Bad arguments to the BTF and simulation libraries raise ParameterError (not SchemaError) with a
message naming what was expected; SchemaError stays for datasets that violate their schema."""

from __future__ import annotations

import numpy as np
import pytest
from cgstore.formats.errors import CgstoreError, ParameterError, SchemaError


def _region():
    from cgstore.formats.regions import parse_region

    parse_region("1,2,3", "--sample-region")


def _ranks():
    from cgstore.btfstore.factorize.compress import parse_ranks

    parse_ranks("200,a")


def _samples():
    from cgstore.btfstore.sparse.sampling_plans import check_sample_count

    check_sample_count(3, 40, 2)


def _global():
    from cgstore.btfstore.sparse.global_model import global_model

    global_model([])


def _constraints():
    from cgstore.btfstore.enlarge.constraints import constraint_pairs

    constraint_pairs("five", np.zeros(3), np.zeros(3))


def _lambda():
    from cgstore.btfstore.enlarge.texture_optimisation import texture_optimisation

    z = np.zeros((2, 8, 8))
    texture_optimisation(z, z, z, lam=-1.0)


def _recipe(tmp_path):
    from cgstore.btfstore.synthesis.database import generate_database

    generate_database(tmp_path / "db.h5", ["plastic"], 1)


def _if_exists(tmp_path):
    from cgstore.formats import store
    from cgstore.formats.samples import sample_btf

    store.write_dataset(tmp_path / "s.h5", "btf/x", sample_btf(), if_exists="always")


def _sph_dim():
    from cgstore.sims.sph.solver import SolverSettings

    SolverSettings(dim=4)


def _sph_clamp():
    from cgstore.sims.sph.solver import SolverSettings

    SolverSettings(pressure_clamp="sometimes")


def _kernel_dim():
    from cgstore.sims.sph.kernels import cubic_sigma

    cubic_sigma(1.0, 5)


def _head_markers():
    from cgstore.sims.gaze.bodypoints import parse_head_markers

    parse_head_markers("LFHD,LBHD")


def _cycle_kind():
    import xarray as xr
    from cgstore.sims.gaze.gait import trial_cycles

    trial_cycles(xr.Dataset(), kind="stride", source="guess")


def _rigid_fit():
    from cgstore.sims.gaze.headpose import rigid_body_pitch

    rigid_body_pitch(np.zeros((5, 2, 3)), 2)


def _resample_clock():
    import xarray as xr
    from cgstore.sims.gaze.pipeline import resample_onto

    ds = xr.Dataset({"eye_pitch": ("time_eye", np.zeros(3))}, coords={"time_eye": np.arange(3.0)})
    resample_onto(ds, "eye_pitch", "time_mocap")


CASES = [
    (_region, r"--sample-region must have 4 values x0,y0,w,h, got '1,2,3'"),
    (_ranks, r"ranks must be integers separated by commas, got '200,a'"),
    (_samples, r"3 samples cannot determine 40 basis coefficients .* minimum is ceil\(40 / 2\^2\)"),
    (_global, r"global_model: no cluster models to merge"),
    (_constraints, r"unknown constraint set 'five'; choose from top, random10, mean"),
    (_lambda, r"texture optimisation: lambda must be finite and >= 0, got -1.0"),
    (_recipe, r"no generator recipe for class 'plastic'; choose from"),
    (_if_exists, r"if_exists='always'; expected one of fail, replace_group, replace_file"),
    (_sph_dim, r"dim must be 1, 2 or 3, got 4"),
    (_sph_clamp, r"pressure_clamp must be one of \["),
    (_kernel_dim, r"dimension must be 1, 2 or 3, got 5"),
    (_head_markers, r"head markers 'LFHD,LBHD': expected FRONT/BACK pairs"),
    (_cycle_kind, r"cycle source 'guess': expected auto, events, stored or detect"),
    (_rigid_fit, r"a rigid-body head fit needs three or more markers, got \(2,\)"),
    (_resample_clock, r"trial has no clock 'time_mocap'; clocks: \['time_eye'\]"),
]


@pytest.mark.parametrize(("call", "message"), CASES, ids=[c.__name__.strip("_") for c, _ in CASES])
def test_bad_arguments_raise_parameter_error(call, message, tmp_path):
    args = (tmp_path,) if call.__code__.co_argcount else ()
    with pytest.raises(ParameterError, match=message) as info:
        call(*args)
    assert isinstance(info.value, CgstoreError) and not isinstance(info.value, SchemaError)
