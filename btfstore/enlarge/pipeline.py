"""BTF enlargement (Steinhausen et al., Algorithm 1) on the store: from a sample region to a target.

Pipeline, for a stored spatially complete ``btf`` M:

1. inputs (sec. 3.2, :mod:`btfstore.enlarge.inputs`): crop the sample region
   S, its rank-k SVD in log range reduction ``U_S Sigma_S V_S^T``, the
   constraint images C of the target and C_S of the sample, the constraint
   rows A of ``U_S``;
2. texture optimisation of ``Sigma V^T`` controlled by C
   (:mod:`btfstore.enlarge.texture_optimisation`, lambda, neighbourhood 8,
   levels 1/4, 1/2, 1);
3. alternation of statistical synthesis (:mod:`btfstore.enlarge.statistical_synthesis`)
   and the constrained QP (:mod:`btfstore.enlarge.constrained_qp`) until the result
   stops changing;
4. the result ``M~ = U_S Sigma~ V~^T`` (Eq. 7) is written as a ``btf_factors``
   dataset (one channel group, rows (light, view, channel), ``V`` the
   synthesised Sigma V^T with unit rows and ``S`` the row norms), so it
   decodes like any compressed BTF.

M may be any stored BTF: a ``btf`` in any colour space or a ``btf_factors``
store (a converted Bonn DFMF/FMF file), read region by region
(:mod:`btfstore.enlarge.source`), never decoded whole.

Output of Algorithm 1 (``final="synthesis"``, the default): the paper's
loop is ``R' <- Statistical Synthesis on R; R <- Quadratic Programming on R
and R'`` "while R != R'", followed by "Sigma V <- Remove constraint
information from R'; return Sigma V": the output is the last statistical
synthesis ``R'``, not the last QP solution. Here the constraint images are
not channels of the synthesised texture (they are the QP's equality
constraints), so there is nothing to remove. ``final="qp"`` returns the
last QP solution instead (which satisfies ``A z = b`` exactly).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats import store
from cgstore.formats.errors import ParameterError
from cgstore.formats.progress import Progress, notify

from .constrained_qp import AlternationResult, alternate_synthesis_and_qp
from .inputs import EnlargementInputs, Region, SampleSVD, prepare_inputs
from .source import BTFSource, measure_reads, peak_rss_bytes
from .statistical_synthesis import check_statistics_choice, statistical_synthesis
from .texture_optimisation import (
    KWATRA_ROBUST_EXPONENT,
    PAPER_LAMBDA,
    PAPER_LEVELS,
    PAPER_NEIGHBOURHOOD,
    TextureOptimisationResult,
    texture_optimisation,
)

if TYPE_CHECKING:
    import xarray as xr

#: What :func:`enlarge_btf` returns: Algorithm 1's R' (the last synthesis) or the last QP.
FINAL_CHOICES = ("synthesis", "qp")

#: Views (light x view pairs) of Dome I, for which the paper chose lambda = 20 000.
DOME1_VIEWS = 151 * 151


def paper_lambda(n_light: int, n_view: int) -> float:
    """Lambda with the paper's constraint/neighbourhood ratio for another sampling.

    ``20000 * (lights * views) / 22801``: 20 000 for Dome I (151 x 151).

    Examples
    --------
    >>> paper_lambda(151, 151)
    20000.0
    """
    return PAPER_LAMBDA * (n_light * n_view) / DOME1_VIEWS


@dataclass
class EnlargementResult:
    """Stages and timings of one enlargement."""

    inputs: EnlargementInputs
    texture: TextureOptimisationResult
    alternation: AlternationResult
    lam: float
    seconds: dict[str, float] = field(default_factory=dict)
    output: str = ""
    group: str = ""
    final: str = "synthesis"
    memory: dict[str, Any] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def Z_texture(self) -> np.ndarray:
        """(k, H, W) after texture optimisation only (Table 1, column 1)."""
        return self.texture.Z

    @property
    def Z_synthesis(self) -> np.ndarray:
        """(k, H, W) texture optimisation plus statistical synthesis (column 2)."""
        return self.alternation.Z_first_synthesis

    @property
    def Z_qp(self) -> np.ndarray:
        """(k, H, W) the last QP solution (meets ``A z = b``)."""
        return self.alternation.Z

    @property
    def Z_last_synthesis(self) -> np.ndarray:
        """(k, H, W) the last statistical synthesis, Algorithm 1's output ``R'``."""
        return self.alternation.Z_last_synthesis

    @property
    def Z_final(self) -> np.ndarray:
        """(k, H, W) the method's output (column 3): ``R'`` or, with ``final="qp"``, the QP's."""
        return self.Z_qp if self.final == "qp" else self.Z_last_synthesis

    def summary(self) -> dict[str, Any]:
        inp = self.inputs
        return {
            "sample_region": inp.sample_region.as_text(),
            "target_region": inp.target_region.as_text(),
            "constraints": inp.constraints.kind,
            "pairs": inp.constraints.pairs,
            "rank": int(inp.sample.S.size),
            "lambda": self.lam,
            "levels": [
                {
                    "factor": lv.factor,
                    "target_shape": list(lv.target_shape),
                    "neighbourhood": lv.neighbourhood,
                    "iterations": lv.iterations,
                    "converged": lv.converged,
                }
                for lv in self.texture.levels
            ],
            "qp_iterations": len(self.alternation.changes),
            "qp_converged": self.alternation.converged,
            "qp_changes": self.alternation.changes,
            "qp_synthesis_gaps": self.alternation.gaps,
            "final": self.final,
            "constraint_residual": self.alternation.residuals[-1],
            "final_constraint_residual": self.final_residual(),
            "synthesis_seconds": self.alternation.synthesis_seconds,
            "qp_seconds": self.alternation.qp_seconds,
            "seconds": self.seconds,
            "memory": self.memory,
            "options": self.options,
            "output": self.output,
            "group": self.group,
        }

    def final_residual(self) -> float:
        """``max |A z - b|`` of the output (0 up to rounding for ``final="qp"``)."""
        from .constrained_qp import constraint_residual

        Z = self.Z_final
        b = self.inputs.constraints.images
        return constraint_residual(self.inputs.A, b.reshape(b.shape[0], -1), Z.reshape(len(Z), -1))


def factors_dataset(result: EnlargementResult, Z: np.ndarray | None = None) -> xr.Dataset:
    """The ``btf_factors`` dataset of ``U_S`` and a synthesised Sigma V^T (default the final)."""
    from cgstore.formats.color_models import color_model_from_config
    from cgstore.formats.schemas import btf_factors

    from .source import BTFSource

    inp = result.inputs
    Z = result.Z_final if Z is None else Z
    k, H, W = Z.shape
    norms = np.linalg.norm(Z.reshape(k, -1), axis=1)
    safe = np.where(norms > 0, norms, 1.0)
    V = (Z / safe[:, None, None]).astype(np.float32)
    src = BTFSource.open(inp.source["file"], inp.source["group"])
    angles = src.angles
    sampling = str(src.attrs.get("sampling", "custom"))
    names = color_model_from_config(inp.sample.color_model).coded_names(src.channel)
    params = result.summary()
    params.pop("output", None)
    params.pop("group", None)
    return btf_factors.from_numpy(
        inp.sample.U[None].astype(np.float32),
        norms[None],
        V[None],
        *angles,
        channel=names,
        color_space="yuv_log" if inp.sample.color_model.get("name") == "yuv_log" else "linear_rgb",
        sampling=sampling,
        color_model=json.dumps(inp.sample.color_model),
        source_file=f"{inp.source['file']}:{inp.source['group']}",
        reader="cgstore.btfstore.enlarge.pipeline (Steinhausen et al. Algorithm 1)",
        enlargement=json.dumps(params),
    )


def enlarge_btf(
    path: str | os.PathLike,
    group: str | None,
    sample_region: Region | str,
    out_path: str | os.PathLike | None = None,
    out_group: str | None = None,
    *,
    constraints: str = "top",
    target_region: Region | str | None = None,
    rank: int = 64,
    lam: float | None = None,
    neighbourhood: int = PAPER_NEIGHBOURHOOD,
    levels: Sequence[float] = PAPER_LEVELS,
    max_iter: int = 8,
    n_components: int | None = 32,
    alpha: float = 1.0,
    beta: float = 1.0,
    tol: float = 1e-2,
    max_qp_iter: int = 5,
    pyramid_height: int | None = None,
    matched_scales: int | None = None,
    n_random: int = 9,
    seed: int = 0,
    svd_method: str = "auto",
    work_dir: str | os.PathLike | None = None,
    overwrite: bool = False,
    sample: SampleSVD | None = None,
    final: str = "synthesis",
    robust_exponent: float = KWATRA_ROBUST_EXPONENT,
    statistics: str = "full",
    mean_colour: str = "average",
    progress: Progress | None = None,
) -> EnlargementResult:
    """Enlarge the sample region of a stored BTF to the target region (Algorithm 1).

    Parameters
    ----------
    path, group
        Stored, spatially complete BTF: a ``btf`` (any colour space) or a
        ``btf_factors`` store (e.g. a converted Bonn DFMF/FMF file), read
        region by region; the constraint images are taken from it.
    sample_region
        ``x0,y0,w,h`` of the fully measured region S.
    out_path, out_group
        Where to write the ``btf_factors`` result (``None``: not written);
        default group ``btf_factors/<name>_enlarged_<constraints>``.
    constraints
        ``"top"``, ``"random10"`` or ``"mean"``.
    target_region
        ``x0,y0,w,h`` to reconstruct (default the whole stored BTF).
    rank
        Components k of the sample SVD (the paper's references use 64).
    lam
        Constraint weight lambda; default :func:`paper_lambda` of the
        sampling (20 000 for Dome I).
    neighbourhood, levels, max_iter, n_components
        Texture optimisation (see :func:`texture_optimisation`).
    alpha, beta
        QP weights of the values before / after statistical synthesis.
    tol, max_qp_iter
        Stopping test of the alternation (relative change) and its cap.
    pyramid_height
        Scales of the steerable pyramid (default as many as fit, <= 4).
    matched_scales
        Finest band-pass scales whose statistics are matched (default all).
    n_random, seed
        Random constraint pairs besides the top one (``random10``) and the
        seed of every random choice.
    svd_method
        ``"auto"``, ``"numpy"``, ``"empca"`` or ``"merge"`` for the sample SVD.
    work_dir
        Folder for the cropped sample (default a temporary folder).
    overwrite
        Replace ``out_group`` if ``out_path`` holds it.
    sample
        Precomputed SVD of the sample region (see
        :func:`btfstore.enlarge.inputs.prepare_inputs`), e.g. shared by the
        three constraint sets of an experiment.
    final
        ``"synthesis"``: Algorithm 1's output, the last statistical synthesis
        R'; ``"qp"``: the last QP solution (meets the constraints exactly).
    robust_exponent
        Kwatra's robust exponent r of the texture energy (0.8; 2: plain
        least squares, the literal Eq. 2), see :func:`texture_optimisation`.
    statistics
        ``"full"``: the Portilla-Simoncelli statistics the synthesis imposes
        (:mod:`btfstore.enlarge.statistical_synthesis`); ``"subset"``: only
        the subband histograms and pixel range (the earlier behaviour).
    mean_colour
        How the ``"mean"`` constraint image is formed: ``"average"`` (the
        text), ``"sum"`` (Eq. 10 as printed) or ``"coded"`` (the average of
        the coded images, consistent with ``A``); see README.
    progress
        Optional ``progress(message)`` per stage, level and iteration.

    Returns
    -------
    EnlargementResult
    """

    def say(message: str) -> None:
        notify(progress, message)

    if final not in FINAL_CHOICES:
        raise ParameterError(f"unknown final result {final!r}; choose {'|'.join(FINAL_CHOICES)}")
    check_statistics_choice(statistics)
    with measure_reads() as meter:
        result = _enlarge(
            path,
            group,
            sample_region,
            constraints=constraints,
            target_region=target_region,
            rank=rank,
            lam=lam,
            neighbourhood=neighbourhood,
            levels=levels,
            max_iter=max_iter,
            n_components=n_components,
            alpha=alpha,
            beta=beta,
            tol=tol,
            max_qp_iter=max_qp_iter,
            pyramid_height=pyramid_height,
            matched_scales=matched_scales,
            n_random=n_random,
            seed=seed,
            svd_method=svd_method,
            work_dir=work_dir,
            sample=sample,
            robust_exponent=robust_exponent,
            statistics=statistics,
            mean_colour=mean_colour,
            progress=progress,
        )
    result.final = final
    src = BTFSource.open(path, group)
    result.memory = {
        "source_kind": src.kind,
        "decoded_bytes": src.decoded_bytes,
        "largest_read_bytes": meter.largest_bytes,
        "read_bytes": meter.total_bytes,
        "read_blocks": meter.blocks,
        "peak_rss_bytes": peak_rss_bytes(),
    }
    if out_path is not None:
        name = result.inputs.source["group"].rsplit("/", 1)[-1]
        out_group = out_group or f"btf_factors/{name}_enlarged_{constraints}"
        t3 = time.perf_counter()
        if_exists = "replace_group" if overwrite else "fail"
        result.group = store.write_dataset(
            out_path, out_group, factors_dataset(result), if_exists=if_exists
        )
        result.output = os.fspath(out_path)
        result.seconds["write"] = time.perf_counter() - t3
        say(f"wrote {result.output}:{result.group}")
    result.seconds["total"] = sum(result.seconds.values())
    return result


def _enlarge(
    path: str | os.PathLike,
    group: str | None,
    sample_region: Region | str,
    *,
    constraints: str,
    target_region: Region | str | None,
    rank: int,
    lam: float | None,
    neighbourhood: int,
    levels: Sequence[float],
    max_iter: int,
    n_components: int | None,
    alpha: float,
    beta: float,
    tol: float,
    max_qp_iter: int,
    pyramid_height: int | None,
    matched_scales: int | None,
    n_random: int,
    seed: int,
    svd_method: str,
    work_dir: str | os.PathLike | None,
    sample: SampleSVD | None,
    robust_exponent: float,
    statistics: str,
    mean_colour: str,
    progress: Progress | None,
) -> EnlargementResult:
    def say(message: str) -> None:
        notify(progress, message)

    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=work_dir) as tmp:
        inputs = prepare_inputs(
            path,
            group,
            sample_region,
            constraints=constraints,
            target_region=target_region,
            rank=rank,
            work_dir=tmp,
            n_random=n_random,
            seed=seed,
            svd_method=svd_method,
            sample=sample,
            mean_colour=mean_colour,
            progress=progress,
        )
    seconds["inputs"] = time.perf_counter() - t0
    k = inputs.sample.S.size
    say(
        f"inputs: sample {inputs.sample_region.as_text()} (rank {k}), target "
        f"{inputs.target_region.as_text()}, {len(inputs.constraints.pairs)} constraint "
        f"image(s) ({constraints})"
    )
    if inputs.A.shape[0] > k:
        say(
            f"warning: {inputs.A.shape[0]} constraint rows exceed rank {k}; the QP satisfies "
            "them in the least-squares sense"
        )
    lam = paper_lambda(inputs.n_light, inputs.n_view) if lam is None else float(lam)
    t1 = time.perf_counter()
    texture = texture_optimisation(
        inputs.Z,
        inputs.constraints.sample_images,
        inputs.constraints.images,
        lam=lam,
        neighbourhood=neighbourhood,
        levels=levels,
        max_iter=max_iter,
        n_components=n_components,
        robust_exponent=robust_exponent,
        seed=seed,
        progress=progress,
    )
    seconds["texture_optimisation"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    exemplar = inputs.Z

    def synthesise(R: np.ndarray) -> np.ndarray:
        return statistical_synthesis(
            R,
            exemplar,
            height=pyramid_height,
            matched_scales=matched_scales,
            statistics=statistics,
        )

    alternation = alternate_synthesis_and_qp(
        texture.Z,
        inputs.A,
        inputs.constraints.images,
        synthesise,
        alpha=alpha,
        beta=beta,
        tol=tol,
        max_iter=max_qp_iter,
        progress=progress,
    )
    seconds["synthesis_and_qp"] = time.perf_counter() - t2
    options = {
        "robust_exponent": robust_exponent,
        "statistics": statistics,
        "mean_colour": mean_colour,
    }
    return EnlargementResult(inputs, texture, alternation, lam, seconds, options=options)


def check_constraint_choice(kind: str) -> str:
    """Validate a constraint-set name (for the CLI)."""
    from .inputs import CONSTRAINT_KINDS

    if kind not in CONSTRAINT_KINDS:
        raise ParameterError(
            f"unknown constraint set {kind!r}; choose {'|'.join(CONSTRAINT_KINDS)}"
        )
    return kind
