"""Controlled texture optimisation (Kwatra et al. 2005) on the Sigma V^T part of a BTF sample.

The exemplar is the sample's ``Z = Sigma_S V_S^T`` (k, h, w) stacked with its
constraint images ``C_S`` (c, h, w); the output is ``X`` (k, H, W) whose
constraint channels are the target's constraint images ``u = C`` (c, H, W).
The energy (Steinhausen et al., Eq. 2-3) is

``E(X) = sum_p ||x_p - z_p||^2 + lambda * sum_p ||u_p - c_p||^2``

where ``x_p`` is the ``n`` x ``n`` neighbourhood of ``X`` at corner ``p``
(corners every ``n // 4`` texels, as in Kwatra et al.), ``z_p`` and ``c_p``
the Sigma V^T and constraint channels of the exemplar neighbourhood matched
to ``p``. The constraint term is how far the matched exemplar
neighbourhoods' constraint images are from the target's; weighting it by
``lambda`` per value makes a constraint value count like one value of each
of the sample's ABRDFs (the paper's lambda = 20 000 against 151 x 151 =
22 801 views: "nearly one-to-one"). The output's constraint channels are
held at ``u`` (the measured photographs), so the optimisation is over the
Sigma V^T channels only:

- E step: for every output corner the nearest exemplar neighbourhood of the
  feature image ``[X; sqrt(lambda) u]`` among ``[Z; sqrt(lambda) C_S]``
  (PCA-reduced neighbourhoods, exact k-d tree search,
  :mod:`btfstore.enlarge.patch_search`);
- M step: ``X`` = the weighted average of the overlapping matched
  neighbourhoods, weight ``w_p = ||x_p - z_p||^(r - 2)`` from the current
  ``X`` (one step of iteratively re-weighted least squares, IRLS).

Robust re-weighting (Kwatra et al. 2005, sec. 3.1): Kwatra et al. write the
texture energy first as the squared distance (their Eq. 1, which
Steinhausen et al. copy as Eq. 2, ``sum_p ||x_p - z_p||^2``) and then
minimise the robust ``sum_p ||x_p - z_p||^r`` with ``r = 0.8``, "which is
more robust to outliers", by IRLS with the weights above. Steinhausen et al.
use "Texture Optimization as proposed by Kwatra et al. [Kwa05]" (sec. 2.2,
3.1) without naming r; the default here is therefore Kwatra's ``r = 0.8``
(:data:`KWATRA_ROBUST_EXPONENT`), and ``robust_exponent=2`` gives the
literal Eq. 2 (plain least squares, equal weights). The matching (E step) is
the same for every r: ``||.||^r`` is monotone in ``||.||``. The constraint
term keeps its squared form (Eq. 3), as in Kwatra et al.'s controlled
synthesis. :func:`robust_m_step` runs several IRLS steps for fixed matches;
each step cannot raise the robust energy (IRLS is a majorise-minimise method
for ``0 < r <= 2``).

Multi-level: levels ``1/4, 1/2, 1`` of the texture size (area-averaged
exemplar and constraints), neighbourhood ``8`` (clamped to the level's size);
the first level starts from the exemplar texel whose constraint values are
nearest to ``u``, later levels from the upsampled result. A level stops when
no match changes (or after ``max_iter`` iterations).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError
from cgstore.formats.progress import Progress, notify

from .patch_search import PatchIndex, patch_corners

#: Kwatra et al.'s robust exponent r of ``sum_p ||x_p - z_p||^r`` (2: plain least squares).
KWATRA_ROBUST_EXPONENT = 0.8

#: The paper's constraint weight (Dome I, 151 x 151 views).
PAPER_LAMBDA = 20000.0
#: The paper's neighbourhood size [ABRDFs] and level factors.
PAPER_NEIGHBOURHOOD = 8
PAPER_LEVELS = (0.25, 0.5, 1.0)


@dataclass
class LevelReport:
    """One level of the optimisation."""

    factor: float
    exemplar_shape: tuple[int, int]
    target_shape: tuple[int, int]
    neighbourhood: int
    energies: list[float] = field(default_factory=list)
    changed: list[float] = field(default_factory=list)
    converged: bool = False

    @property
    def iterations(self) -> int:
        return len(self.energies)


@dataclass
class TextureOptimisationResult:
    """Synthesised Sigma V^T (k, H, W) and the per-level history."""

    Z: np.ndarray
    levels: list[LevelReport]


def check_texture_inputs(
    exemplar: np.ndarray, exemplar_constraints: np.ndarray, constraints: np.ndarray
) -> None:
    """Raise :class:`ParameterError` for inconsistent shapes, :class:`NumericalError` for NaN."""
    for name, arr in (
        ("exemplar (Sigma V^T)", exemplar),
        ("sample constraint images C_S", exemplar_constraints),
        ("constraint images C", constraints),
    ):
        if np.ndim(arr) != 3:
            raise ParameterError(
                f"texture optimisation: {name} must be (channel, y, x), got shape {np.shape(arr)}"
            )
        if not np.isfinite(arr).all():
            raise NumericalError(f"texture optimisation: {name} holds NaN or Inf")
    if exemplar_constraints.shape[1:] != exemplar.shape[1:]:
        raise ParameterError(
            "texture optimisation: sample constraint images C_S are "
            f"{exemplar_constraints.shape[1]} x {exemplar_constraints.shape[2]} texels, expected "
            f"the sample's {exemplar.shape[1]} x {exemplar.shape[2]}"
        )
    if constraints.shape[0] != exemplar_constraints.shape[0]:
        raise ParameterError(
            f"texture optimisation: {constraints.shape[0]} constraint channels in C but "
            f"{exemplar_constraints.shape[0]} in C_S; they must be the same images"
        )


#: Channels per ``cv2.resize`` call: OpenCV's area interpolation takes at most 4 channels
#: when the scale ratio is not an integer (it refuses more).
_RESIZE_CHANNELS = 4


def resize_channels(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Resize (channel, h, w) to (channel, *shape): area average down, bilinear up.

    Works for any channel count and any sizes (OpenCV is called on at most
    four channels at a time, the most its area interpolation takes for a
    non-integer ratio).
    """
    import cv2

    h, w = image.shape[1:]
    if (h, w) == tuple(shape):
        return image.copy()
    interp = cv2.INTER_AREA if shape[0] <= h and shape[1] <= w else cv2.INTER_LINEAR
    out = np.empty((image.shape[0],) + tuple(shape), np.float64)
    step = _RESIZE_CHANNELS
    for c0 in range(0, image.shape[0], step):
        part = np.ascontiguousarray(np.moveaxis(image[c0 : c0 + step], 0, -1), np.float64)
        res = cv2.resize(part, (shape[1], shape[0]), interpolation=interp)
        out[c0 : c0 + step] = np.moveaxis(res.reshape(shape[0], shape[1], -1), -1, 0)
    return out


def _level_shape(shape: tuple[int, int], factor: float) -> tuple[int, int]:
    return (max(1, int(round(shape[0] * factor))), max(1, int(round(shape[1] * factor))))


def initial_guess(
    exemplar: np.ndarray, exemplar_constraints: np.ndarray, constraints: np.ndarray
) -> np.ndarray:
    """Per texel, the exemplar texel whose constraint values are nearest (k-d tree)."""
    from scipy.spatial import cKDTree

    c = exemplar_constraints.shape[0]
    tree = cKDTree(exemplar_constraints.reshape(c, -1).T)
    _, idx = tree.query(constraints.reshape(c, -1).T, k=1, workers=-1)
    flat = exemplar.reshape(exemplar.shape[0], -1)[:, idx]
    return flat.reshape((exemplar.shape[0],) + constraints.shape[1:])


def neighbourhood_distances(
    X: np.ndarray,
    E: np.ndarray,
    ys: np.ndarray,
    xs: np.ndarray,
    qy: np.ndarray,
    qx: np.ndarray,
    n: int,
) -> np.ndarray:
    """``||x_p - z_p||`` (P,) of the output neighbourhoods at ``(ys, xs)`` and their matches."""
    d2 = np.zeros(len(ys))
    for dy in range(n):
        for dx in range(n):
            dz = X[:, ys + dy, xs + dx] - E[:, qy + dy, qx + dx]
            d2 += np.einsum("ij,ij->j", dz, dz)
    return np.sqrt(d2)


@dataclass
class RobustStep:
    """Result of :func:`robust_m_step`: ``X`` and the robust energy before/after each step."""

    X: np.ndarray
    energies: list[float]


def robust_m_step(
    E: np.ndarray,
    X: np.ndarray,
    ys: np.ndarray,
    xs: np.ndarray,
    qy: np.ndarray,
    qx: np.ndarray,
    n: int,
    r: float = KWATRA_ROBUST_EXPONENT,
    *,
    iterations: int = 1,
    eps: float | None = None,
) -> RobustStep:
    """IRLS M step of Kwatra et al.: minimise ``sum_p ||x_p - z_p||^r`` for fixed matches.

    Each step computes ``w_p = max(||x_p - z_p||, eps)^(r - 2)`` from the
    current ``X`` and sets every texel to the ``w``-weighted average of the
    matched exemplar values covering it. Texels no neighbourhood covers keep
    their value. The corners ``(ys, xs)`` must be distinct (as
    :func:`patch_corners` gives them).

    Parameters
    ----------
    E
        (k, h, w) exemplar.
    X
        (k, H, W) current output (the weights' starting point).
    ys, xs, qy, qx
        Output neighbourhood corners and their matched exemplar corners (P,).
    n
        Neighbourhood side [texels].
    r
        Robust exponent, ``0 < r <= 2`` (2: the plain average).
    iterations
        IRLS steps (Kwatra et al. take one per EM iteration).
    eps
        Distance floor of the weights (default ``1e-6`` of the RMS distance,
        so an exactly matched neighbourhood does not take all the weight).

    Returns
    -------
    RobustStep
        ``energies[0]`` is the robust energy of the input ``X``, then one
        value after each step.

    Examples
    --------
    >>> from cgstore.btfstore.enlarge.patch_search import patch_corners
    >>> rng = np.random.default_rng(0)
    >>> E, X = rng.random((2, 6, 6)), rng.random((2, 6, 6))
    >>> ys, xs = patch_corners(6, 6, 3)
    >>> qy, qx = rng.integers(0, 4, (2, ys.size))
    >>> out = robust_m_step(E, X, ys, xs, qy, qx, 3, iterations=5)
    >>> all(b <= a for a, b in zip(out.energies, out.energies[1:]))
    True
    """
    if not 0 < r <= 2:
        raise ParameterError(f"texture optimisation: robust exponent must be in (0, 2], got {r}")
    X = np.array(X, np.float64)
    dist = neighbourhood_distances(X, E, ys, xs, qy, qx, n)
    energies = [float(np.sum(dist**r))]
    for _ in range(iterations):
        # weights relative to the RMS distance (a common factor does not change the
        # weighted average, and keeps the powers finite); all distances zero: equal
        rms = float(np.sqrt(np.mean(dist**2))) if dist.size else 0.0
        if rms > 0:
            floor = 1e-6 * rms if eps is None else eps
            w = (np.maximum(dist, floor) / rms) ** (r - 2.0)
        else:
            w = np.ones_like(dist)
        acc = np.zeros_like(X)
        wsum = np.zeros(X.shape[1:])
        for dy in range(n):
            for dx in range(n):
                wsum[ys + dy, xs + dx] += w  # distinct texels for one offset
                acc[:, ys + dy, xs + dx] += w * E[:, qy + dy, qx + dx]
        covered = wsum > 0
        X = np.where(covered, acc / np.where(covered, wsum, 1.0), X)
        dist = neighbourhood_distances(X, E, ys, xs, qy, qx, n)
        energies.append(float(np.sum(dist**r)))
    return RobustStep(X, energies)


def _em_level(
    E: np.ndarray,
    CS: np.ndarray,
    X: np.ndarray,
    U: np.ndarray,
    lam: float,
    n: int,
    report: LevelReport,
    *,
    max_iter: int,
    n_components: int | None,
    step: int | None,
    seed: int,
    progress: Progress | None,
    level_index: int,
    robust_exponent: float = 2.0,
) -> np.ndarray:
    w = np.sqrt(lam)
    index = PatchIndex(np.concatenate([E, w * CS]), n, n_components, seed=seed)
    ys, xs = patch_corners(X.shape[1], X.shape[2], n, step or max(1, n // 4))
    count = np.zeros(X.shape[1:])
    for dy in range(n):
        for dx in range(n):
            count[ys + dy, xs + dx] += 1.0
    prev: np.ndarray | None = None
    wU = w * U
    for it in range(max_iter):
        qy, qx, _ = index.query(np.concatenate([X, wU]), ys, xs)
        if robust_exponent == 2.0:
            acc = np.zeros_like(X)
            for dy in range(n):
                for dx in range(n):
                    acc[:, ys + dy, xs + dx] += E[:, qy + dy, qx + dx]
            X = acc / count
        else:
            X = robust_m_step(E, X, ys, xs, qy, qx, n, robust_exponent).X
        dist = neighbourhood_distances(X, E, ys, xs, qy, qx, n)
        dc2 = 0.0
        for dy in range(n):
            for dx in range(n):
                dc = U[:, ys + dy, xs + dx] - CS[:, qy + dy, qx + dx]
                dc2 += float(np.einsum("ij,ij->", dc, dc))
        energy = float(np.sum(dist**robust_exponent)) + lam * dc2
        match = qy * E.shape[2] + qx
        changed = 1.0 if prev is None else float(np.mean(match != prev))
        report.energies.append(energy)
        report.changed.append(changed)
        if not np.isfinite(X).all():
            raise NumericalError(
                f"texture optimisation: level {level_index} iteration {it} produced NaN/Inf"
            )
        notify(
            progress,
            f"texture optimisation level {level_index + 1} (x{report.factor:g}, "
            f"{X.shape[1]}x{X.shape[2]}) iteration {it + 1}: energy {energy:.4e}, "
            f"{100 * changed:.1f}% matches changed",
        )
        if prev is not None and changed == 0.0:
            report.converged = True
            break
        prev = match
    return X


def texture_optimisation(
    exemplar: np.ndarray,
    exemplar_constraints: np.ndarray,
    constraints: np.ndarray,
    *,
    lam: float = PAPER_LAMBDA,
    neighbourhood: int = PAPER_NEIGHBOURHOOD,
    levels: Sequence[float] = PAPER_LEVELS,
    max_iter: int = 8,
    n_components: int | None = 32,
    step: int | None = None,
    robust_exponent: float = KWATRA_ROBUST_EXPONENT,
    seed: int = 0,
    progress: Progress | None = None,
) -> TextureOptimisationResult:
    """Multi-level, EM-like controlled texture optimisation.

    Parameters
    ----------
    exemplar
        (k, h, w) the sample's Sigma V^T (Eq. 9).
    exemplar_constraints
        (c, h, w) constraint images of the sample region ``C_S`` (coded values).
    constraints
        (c, H, W) constraint images of the target ``C``.
    lam
        Weight lambda of the constraint term (per squared value).
    neighbourhood
        Neighbourhood side n [texels] (clamped to each level's size).
    levels
        Increasing size factors; the last should be 1.
    max_iter
        Most EM iterations per level.
    n_components
        Principal directions of the neighbourhood PCA (``None``: exact search).
    step
        Spacing of the output neighbourhoods (default ``n // 4``).
    robust_exponent
        Kwatra et al.'s r of ``sum_p ||x_p - z_p||^r`` (default 0.8, one IRLS
        step per EM iteration; 2: Eq. 2's plain least squares).
    seed
        Seed of the PCA subset.
    progress
        Optional ``progress(message)`` after every iteration.

    Returns
    -------
    TextureOptimisationResult
        ``Z`` (k, H, W) float64 and one :class:`LevelReport` per level.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> Z, C = rng.random((4, 12, 12)), rng.random((3, 12, 12))
    >>> out = texture_optimisation(Z, C, C, neighbourhood=4, levels=(0.5, 1.0))
    >>> bool(np.allclose(out.Z, Z))
    True
    """
    exemplar = np.asarray(exemplar, np.float64)
    exemplar_constraints = np.asarray(exemplar_constraints, np.float64)
    constraints = np.asarray(constraints, np.float64)
    check_texture_inputs(exemplar, exemplar_constraints, constraints)
    if not (np.isfinite(lam) and lam >= 0):
        raise ParameterError(f"texture optimisation: lambda must be finite and >= 0, got {lam}")
    if not 0 < robust_exponent <= 2:
        raise ParameterError(
            f"texture optimisation: robust exponent must be in (0, 2], got {robust_exponent}"
        )
    if neighbourhood < 1:
        raise ParameterError(
            f"texture optimisation: neighbourhood must be >= 1, got {neighbourhood}"
        )
    levels = [float(f) for f in levels]
    if not levels or any(not 0 < f <= 1 for f in levels) or sorted(levels) != levels:
        raise ParameterError(f"texture optimisation: levels must increase in (0, 1], got {levels}")
    ex_shape = exemplar.shape[1:]
    tg_shape = constraints.shape[1:]
    X: np.ndarray | None = None
    reports: list[LevelReport] = []
    for li, factor in enumerate(levels):
        es, ts = _level_shape(ex_shape, factor), _level_shape(tg_shape, factor)
        n = min(neighbourhood, *es, *ts)
        if n < 2 and factor < levels[-1]:
            continue  # too coarse for a neighbourhood
        E = resize_channels(exemplar, es)
        CS = resize_channels(exemplar_constraints, es)
        U = resize_channels(constraints, ts)
        X = initial_guess(E, CS, U) if X is None else resize_channels(X, ts)
        report = LevelReport(factor, es, ts, n)
        X = _em_level(
            E,
            CS,
            X,
            U,
            lam,
            n,
            report,
            max_iter=max_iter,
            n_components=n_components,
            step=step,
            seed=seed,
            progress=progress,
            level_index=li,
            robust_exponent=float(robust_exponent),
        )
        reports.append(report)
    assert X is not None
    return TextureOptimisationResult(X, reports)
