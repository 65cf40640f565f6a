"""Eigenspace merging (Hall, Marshall and Martin 2000): fit blocks, merge models pairwise in a tree.

An :class:`EigenModel` summarises ``N`` columns by an orthonormal basis ``U``
(n x k), singular values ``S`` and, for the centred form, their mean. Two
models merge without their data:

- **uncentred** (the SVD form): the merged model is the truncated SVD of
  ``[U1 S1, U2 S2]``, whose left singular structure is that of ``[B1, B2]``;
- **centred** (with means): ``mean = (N1 m1 + N2 m2) / N`` and the scatter
  gains the term ``N1 N2 / N (m1 - m2)(m1 - m2)^T``, i.e. one extra column
  ``sqrt(N1 N2 / N) (m1 - m2)``.

Both reduce to a small SVD: with ``A`` the columns to add, ``G = U1^T A``,
``Q R = qr(A - U1 G)`` (orthogonalised twice), ``[U1 Q] svd([[S1, G], [0, R]])``.
The result is re-orthonormalised (QR + a k x k SVD) after every merge, so
``||U^T U - I||_F`` stays at rounding level over thousands of merges. Each
model also tracks the squared Frobenius norm of its data (``energy``), so the
relative error of the final truncation is known without another pass.

:func:`merged_svd` fits and merges in **Gram form** by default (``form="gram"``;
``"svd"`` is the form above): the same models, computed from small Gram
matrices instead of QR and SVD factorisations of tall ones:

- **leaf** of a block ``B`` (n, w): ``B^T B = V diag(S^2) V^T`` (float64), then
  ``U = B V_k diag(1/S)``: one ``n w^2`` Gram product and one ``2 n w k``
  product, no QR of the tall ``B V_k`` (which :func:`thin_left_svd`
  adds to be orthonormal to rounding);
- **merge** of ``(U_1, S_1)`` and ``(U_2, S_2)``: the columns ``M = [U_1 S_1, A]``
  (``A = U_2 S_2``, plus the mean-difference column of the centred form) have
  the Gram matrix ``[[S_1^2, S_1 U_1^T A], [A^T U_1 S_1, A^T A]]`` with
  ``A^T A = S_2^2`` (``U_2`` orthonormal); its eigenpairs ``W, S^2`` give the
  merged ``U = M W_k diag(1/S)``: one ``2 n k^2`` cross product and one
  ``4 n k^2`` product per merge, where a QR-and-SVD merge
  (:func:`merge`: two orthogonalisations, a CholeskyQR2, the rotation
  and a re-orthonormalisation) costs about 30 ``n k^2``.

Accuracy: the Gram route loses the directions whose singular value is below
about ``sqrt(eps)`` of the largest (they are dropped: they hold less than
``1e-12`` of the energy at :data:`DROP_RATIO`), and ``U`` drifts from
orthonormality by about ``eps s_1 / s_k`` per level of the tree (``1e-13`` for
the ``s_k / s_1 ~ 1e-3`` of BTFs; the test measures it); :func:`merged_svd`
re-orthonormalises the result once at the end.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .empca import (
    Groups,
    SVDResult,
    qr_tall,
    reorthonormalise,
    set_v,
    split_groups,
    t_matmul,
    v_pass,
)
from .matrix import BTFMatrix


@dataclass
class EigenModel:
    """An eigenspace model of ``count`` columns.

    Attributes
    ----------
    U
        (n, k) orthonormal basis, float64.
    S
        (k,) singular values (of the centred data when ``mean`` is set).
    count
        Number of columns summarised.
    energy
        Squared Frobenius norm of the (centred) data.
    mean
        (n,) mean column for the centred form, ``None`` for the uncentred form.
    """

    U: np.ndarray
    S: np.ndarray
    count: int
    energy: float
    mean: np.ndarray | None = None

    @property
    def centred(self) -> bool:
        return self.mean is not None


def orthonormality_error(U: np.ndarray) -> float:
    """``||U^T U - I||_F``."""
    return float(np.linalg.norm(U.T @ U - np.eye(U.shape[1])))


def fit_model(B: np.ndarray, k: int, *, centred: bool = False) -> EigenModel:
    """Eigenspace model of the columns of ``B`` (n, w), at most ``k`` components.

    Examples
    --------
    >>> B = np.arange(12.0).reshape(4, 3)
    >>> fit_model(B, 2).S.round(6).tolist() == np.linalg.svd(B)[1][:2].round(6).tolist()
    True
    """
    B = np.asarray(B, dtype=np.float64)
    mean = None
    if centred:
        mean = B.mean(axis=1) if B.shape[1] else np.zeros(B.shape[0])
        B = B - mean[:, None]
    U, S = thin_left_svd(B, k)
    return EigenModel(U, S, int(B.shape[1]), float(np.einsum("ij,ij->", B, B)), mean)


#: Extra components the intermediate models of :func:`merged_svd` keep. On a 22801 x 1024 Dome I
#: BTF (benchmarks/btf_compression.py) the merged model is 1.0013x, 1.0019x and 1.0021x the
#: Eckart-Young optimum at k = 64, 128 and 200 with 40 (20: 1.0029, 1.0039, 1.0040x; 10: up to
#: 1.0055x; dask svd_compressed QR q=4: 1.0022, 1.0042, 1.0055x); wider leaves (2 q texels) keep
#: the cost about the same.
DEFAULT_OVERSAMPLE = 40

#: Smallest kept ``s_k / s_1`` for which :func:`thin_left_svd` trusts the Gram route.
GRAM_MIN_RATIO = 1e-6


def thin_left_svd(B: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Leading ``k`` left singular vectors and values of ``B`` (n, w), float64.

    A tall block (``n >= 4 w``, the leaf of a merge: 22801 rows x a few
    hundred texels) goes through the Gram matrix, 7-9x faster than LAPACK's
    SVD of the tall matrix: ``B^T B = V diag(S^2) V^T``, ``Y = B V_k``, then
    a thin QR of ``Y`` (:func:`~btfstore.factorize.empca.qr_tall`) and a k x k SVD
    (``Y = Q R``, ``R = W diag(S) Z^T``, ``U = Q W``), so ``U`` is orthonormal
    to rounding. The Gram route squares the condition number; it is used only
    when every kept singular value is at least :data:`GRAM_MIN_RATIO` of the
    largest (then the error of ``U`` is about ``eps / ratio^2 ~ 1e-4`` at
    worst, rounding level for the usual ratios of 1e-3); otherwise (rank-deficient,
    all-zero or narrow blocks) ``numpy.linalg.svd`` of ``B``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> B = rng.standard_normal((400, 30)) * np.logspace(0, -2, 30)
    >>> U, S = thin_left_svd(B, 5)
    >>> bool(np.allclose(S, np.linalg.svd(B, compute_uv=False)[:5], rtol=1e-12))
    True
    >>> bool(np.allclose(U.T @ U, np.eye(5), atol=1e-13))
    True
    """
    n, w = B.shape
    k = int(min(k, n, w))
    if n >= 4 * w and k > 0:
        gram = B.T @ B
        evals, evecs = np.linalg.eigh(gram)
        top = evals[::-1][:k]
        if top[0] > 0 and top[-1] >= top[0] * GRAM_MIN_RATIO**2:
            Q, R = qr_tall(B @ evecs[:, ::-1][:, :k])
            W, S, _ = np.linalg.svd(R)
            return Q @ W, S
    U, S, _ = np.linalg.svd(B, full_matrices=False)
    return U[:, :k], S[:k]


def _add_columns(U1: np.ndarray, S1: np.ndarray, A: np.ndarray, k: int):
    """Left singular structure of ``[U1 diag(S1), A]``, truncated to ``k``."""
    G = t_matmul(U1, A)
    H = A - U1 @ G
    G2 = t_matmul(U1, H)  # orthogonalise twice ("twice is enough")
    H -= U1 @ G2
    G += G2
    Q, R = qr_tall(H)
    k1 = S1.size
    top = np.hstack([np.diag(S1), G])
    bottom = np.hstack([np.zeros((R.shape[0], k1)), R])
    W, S, _ = np.linalg.svd(np.vstack([top, bottom]), full_matrices=False)
    k = min(k, S.size)
    U = np.hstack([U1, Q]) @ W[:, :k]
    return reorthonormalise(U, S[:k])


def merge(a: EigenModel, b: EigenModel, k: int | None = None) -> EigenModel:
    """Merge two eigenspace models (both centred or both uncentred), keeping ``k`` components.

    Parameters
    ----------
    a, b
        Models over the same rows.
    k
        Components kept (default: the larger of the two).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> B = rng.standard_normal((6, 10))
    >>> m = merge(fit_model(B[:, :4], 6), fit_model(B[:, 4:], 6))
    >>> bool(np.allclose(m.S, np.linalg.svd(B, compute_uv=False)))
    True
    """
    if a.centred != b.centred:
        raise ValueError("cannot merge a centred with an uncentred eigenspace model")
    if a.U.shape[0] != b.U.shape[0]:
        raise ValueError(f"models have {a.U.shape[0]} and {b.U.shape[0]} rows")
    k = int(k if k is not None else max(a.S.size, b.S.size))
    if b.count == 0:
        return a
    if a.count == 0:
        return b
    count = a.count + b.count
    if not a.centred:
        U, S = _add_columns(a.U, a.S, b.U * b.S[None, :], k)
        return EigenModel(U, S, count, a.energy + b.energy)
    diff = a.mean - b.mean
    weight = a.count * b.count / count
    A = np.hstack([b.U * b.S[None, :], np.sqrt(weight) * diff[:, None]])
    U, S = _add_columns(a.U, a.S, A, k)
    mean = (a.count * a.mean + b.count * b.mean) / count
    energy = a.energy + b.energy + weight * float(diff @ diff)
    return EigenModel(U, S, count, energy, mean)


def merge_tree(models: Iterable[EigenModel], k: int | None = None) -> EigenModel:
    """Merge models pairwise in a balanced tree (O(log n) models alive at once).

    The result keeps at most ``k`` components (also when there is only one model).
    """
    from .distributed import _tree

    out = _tree(models, lambda a, b: merge(a, b, k))
    if k is not None and out.S.size > k:
        out = EigenModel(out.U[:, :k], out.S[:k], out.count, out.energy, out.mean)
    return out


def fit_block(
    matrix: BTFMatrix, y0: int, y1: int, ks: tuple[int, ...], centred: bool, groups: Groups = None
) -> tuple[EigenModel, ...]:
    """Eigenspace model per channel group of one column block (the leaf of :func:`merged_svd`)."""
    parts = split_groups(matrix.read(y0, y1), matrix.n_channels, groups)
    return tuple(fit_model(B, k, centred=centred) for B, k in zip(parts, ks, strict=True))


class _Merger:
    """Picklable per-group ``merge`` with fixed ranks (for Dask tasks)."""

    def __init__(self, ks: tuple[int, ...]) -> None:
        self.ks = ks

    def __call__(self, a: tuple[EigenModel, ...], b: tuple[EigenModel, ...]):
        return tuple(merge(x, y, k) for x, y, k in zip(a, b, self.ks, strict=True))


def merged_svd(
    matrix: BTFMatrix,
    k: int,
    *,
    oversample: int = DEFAULT_OVERSAMPLE,
    center: bool = False,
    compute_v: bool = False,
    scheduler: Any = None,
    block_texels: int | str | None = "auto",
    form: str = "gram",
    scratch_dir: str | None = None,
) -> SVDResult:
    """Rank-``k`` SVD of a stored BTF matrix by fitting column blocks and merging them in a tree.

    One pass over the data (two with ``compute_v``). Intermediate models keep
    ``q = k + oversample`` components (default :data:`DEFAULT_OVERSAMPLE`),
    which brings the result close to the optimum. ``form="gram"`` (default)
    fits and merges in Gram form (see the module docstring), ``"svd"`` with
    QR and SVD factorisations of the tall matrices (about 2.5x the CPU time,
    the same model to 1e-9). With ``compute_v`` the reported
    ``relative_error`` is the exact projection error of ``U`` (from the V
    pass), else the merged model's own bound (energy minus the kept ``S^2``:
    it counts the energy every truncation in the tree dropped, so it
    overestimates).

    Block width: a block's SVD costs O(rows x width^2) and a merge O(rows x
    q^2), so the total is lowest, and memory smallest, for blocks of a few q
    texels. ``block_texels="auto"`` uses whole texel rows of at least ``2 q``
    texels (never wider than ``matrix.rows_per_block``); an int asks for
    that many texels (rounded up to whole rows); ``None`` keeps
    ``matrix.rows_per_block``.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats import store
    >>> from cgstore.formats.schemas import btf
    >>> refl = np.random.default_rng(1).random((2, 2, 1, 8, 3)).astype(np.float32)
    >>> p = os.path.join(tempfile.mkdtemp(), "b.h5")
    >>> with store.create(p) as st:
    ...     st.write_dataset("btf/r", btf.from_numpy(refl, [0, 1], [0, 0], [0, 1], [0, 0],
    ...                      channel=["Y"]))
    >>> res = merged_svd(BTFMatrix(p, "btf/r", rows_per_block=1), 4)
    >>> bool(np.allclose(res.S, np.linalg.svd(refl.reshape(4, 24), compute_uv=False)))
    True
    """
    (result,) = merged_svd_groups(
        matrix,
        None,
        [k],
        oversample=oversample,
        center=center,
        compute_v=compute_v,
        scheduler=scheduler,
        block_texels=block_texels,
        form=form,
        scratch_dir=scratch_dir,
    )
    return result


def merged_svd_groups(
    matrix: BTFMatrix,
    groups: Groups,
    ranks: list[int] | tuple[int, ...],
    *,
    oversample: int = DEFAULT_OVERSAMPLE,
    center: bool = False,
    compute_v: bool = False,
    scheduler: Any = None,
    block_texels: int | str | None = "auto",
    form: str = "gram",
    progress: Any = None,
    scratch_dir: str | None = None,
) -> list[SVDResult]:
    """:func:`merged_svd` for several channel groups, fitted from the same single pass."""
    from .distributed import get_runner
    from .matrix import prepared

    if form not in ("gram", "svd"):
        raise ValueError(f"form must be 'gram' or 'svd', got {form!r}")

    runner = get_runner(scheduler)
    nl, nv = matrix.shape5[0], matrix.shape5[1]
    sizes = [matrix.shape[0]] if groups is None else [nl * nv * len(g) for g in groups]
    m = matrix.shape[1]
    ks = [int(min(k, n, m)) for k, n in zip(ranks, sizes, strict=True)]
    qs = tuple(int(min(k + max(oversample, 0), n, m)) for k, n in zip(ks, sizes, strict=True))
    nx = matrix.shape5[4]
    if block_texels is not None:
        target = 2 * max(qs) if block_texels == "auto" else int(block_texels)
        rows = max(1, -(-target // nx))
        if block_texels == "auto":
            rows = min(rows, int(matrix.rows_per_block or rows))
        matrix = matrix.with_(rows_per_block=rows)
    with prepared(
        matrix, 1 + bool(compute_v), scratch_dir=scratch_dir, runner=runner, progress=progress
    ) as (matrix, plan):
        try:
            return _merged(matrix, groups, ks, qs, center, compute_v, runner, form, plan)
        finally:
            runner.clear_cache()


def _merged(matrix, groups, ks, qs, center, compute_v, runner, form, plan) -> list[SVDResult]:
    ranges = matrix.block_ranges()
    if form == "gram":
        models = runner.map_tree(gram_fit_block, GramMerger(qs), matrix, ranges, qs, center, groups)
    else:
        models = runner.map_tree(fit_block, _Merger(qs), matrix, ranges, qs, center, groups)
    results = []
    for model, k in zip(models, ks, strict=True):
        U, S = reorthonormalise(model.U[:, :k], model.S[:k])
        err2 = max(model.energy - float(np.sum(S**2)), 0.0)
        rel = float(np.sqrt(err2 / model.energy)) if model.energy > 0 else 0.0
        results.append(
            SVDResult(
                U=U,
                S=S,
                mean=model.mean,
                relative_error=rel,
                passes=1,
                history=[rel],
                squared_norm=model.energy,
                read_plan=plan.as_dict(),
            )
        )
    if compute_v:
        if center:
            # V of the centred data: subtract each group's mean rows from the block
            vm = matrix.with_(center=True, row_mean=_interleave_means(matrix, groups, results))
        else:
            vm = matrix
        Vs = v_pass(vm, [r.U for r in results], [r.S for r in results], runner, groups)
        for res, V in zip(results, Vs, strict=True):
            set_v(res, V)
    return results


def _interleave_means(matrix: BTFMatrix, groups: Groups, results: list[SVDResult]) -> np.ndarray:
    """Row means of the whole matrix assembled from the groups' means."""
    if groups is None:
        return results[0].mean
    nl, nv = matrix.shape5[0], matrix.shape5[1]
    mean = np.zeros((nl * nv, matrix.n_channels))
    for g, res in zip(groups, results, strict=True):
        mean[:, list(g)] = res.mean.reshape(nl * nv, len(g))
    return mean.reshape(-1)


# ----------------------------------------------------------------------------- Gram form

#: Eigenvalues of a Gram matrix below this fraction of its largest are dropped (``s < 1e-6 s_1``).
DROP_RATIO = 1e-12


def _top(K: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Leading ``k`` eigenpairs ``(W, S)`` of the symmetric ``K``, ``S = sqrt(eigenvalue)``."""
    lam, W = np.linalg.eigh((K + K.T) / 2)
    lam, W = lam[::-1][:k], W[:, ::-1][:, :k]
    keep = lam > max(float(lam[0]) if lam.size else 0.0, 0.0) * DROP_RATIO
    keep &= lam > np.finfo(np.float64).tiny
    return W[:, keep], np.sqrt(lam[keep])


def gram_fit(B: np.ndarray, k: int, *, centred: bool = False) -> EigenModel:
    """Eigenspace model of the columns of ``B`` (n, w), at most ``k`` components, in Gram form.

    ``B`` may be float32 (the stored data): the Gram matrix is formed in
    float64, the product ``B V_k`` in ``B``'s dtype (its rounding is far below
    what the truncation discards), ``U`` returned in float64.

    Examples
    --------
    >>> B = np.random.default_rng(0).standard_normal((50, 6)) * np.logspace(0, -2, 6)
    >>> m = gram_fit(B, 3)
    >>> bool(np.allclose(m.S, np.linalg.svd(B, compute_uv=False)[:3]))
    True
    """
    B = np.asarray(B)
    if not np.issubdtype(B.dtype, np.floating):
        B = B.astype(np.float64)
    mean = None
    if centred:
        mean = B.mean(axis=1, dtype=np.float64) if B.shape[1] else np.zeros(B.shape[0])
        B = B - mean.astype(B.dtype)[:, None]
    B64 = B.astype(np.float64, copy=False)
    G = B64.T @ B64
    energy = float(np.trace(G))
    W, S = _top(G, int(min(k, B.shape[1])))
    if S.size == 0:
        return EigenModel(np.zeros((B.shape[0], 0)), S, int(B.shape[1]), energy, mean)
    U = (B @ (W / S[None, :]).astype(B.dtype)).astype(np.float64, copy=False)
    return EigenModel(U, S, int(B.shape[1]), energy, mean)


def gram_merge(a: EigenModel, b: EigenModel, k: int) -> EigenModel:
    """Merge two eigenspace models (both centred or both uncentred) in Gram form, keeping ``k``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> B = rng.standard_normal((40, 10))
    >>> m = gram_merge(gram_fit(B[:, :4], 6), gram_fit(B[:, 4:], 6), 6)
    >>> bool(np.allclose(m.S, np.linalg.svd(B, compute_uv=False)[:6]))
    True
    """
    if a.centred != b.centred:
        raise ValueError("cannot merge a centred with an uncentred eigenspace model")
    if b.count == 0 or b.S.size == 0 and not b.centred:
        return EigenModel(a.U, a.S, a.count + b.count, a.energy + b.energy, a.mean)
    if a.count == 0 or a.S.size == 0 and not a.centred:
        return EigenModel(b.U, b.S, a.count + b.count, a.energy + b.energy, b.mean)
    count = a.count + b.count
    A = b.U * b.S[None, :]
    AtA = np.diag(b.S**2)
    energy = a.energy + b.energy
    mean = None
    if a.centred:
        weight = a.count * b.count / count
        d = np.sqrt(weight) * (a.mean - b.mean)
        bd = t_matmul(b.U, d[:, None])[:, 0] * b.S
        A = np.hstack([A, d[:, None]])
        AtA = np.block([[AtA, bd[:, None]], [bd[None, :], np.array([[d @ d]])]])
        mean = (a.count * a.mean + b.count * b.mean) / count
        energy += float(d @ d)
    cross = a.S[:, None] * t_matmul(a.U, A)  # S_1 U_1^T A
    K = np.block([[np.diag(a.S**2), cross], [cross.T, AtA]])
    W, S = _top(K, k)
    ka = a.S.size
    U = a.U @ (a.S[:, None] * W[:ka] / S[None, :]) + A @ (W[ka:] / S[None, :])
    return EigenModel(U, S, count, energy, mean)


def gram_fit_block(
    matrix: BTFMatrix,
    y0: int,
    y1: int,
    ks: tuple[int, ...],
    centred: bool,
    groups: Groups = None,
    dtype: str = "float32",
) -> tuple[EigenModel, ...]:
    """Gram-form model per channel group of one column block (the leaf of merged_svd)."""
    parts = split_groups(matrix.read(y0, y1, dtype=dtype), matrix.n_channels, groups)
    return tuple(gram_fit(B, k, centred=centred) for B, k in zip(parts, ks, strict=True))


class GramMerger:
    """Picklable per-group :func:`gram_merge` with fixed ranks (for Dask tasks)."""

    def __init__(self, ks: tuple[int, ...]) -> None:
        self.ks = ks

    def __call__(self, a: tuple[EigenModel, ...], b: tuple[EigenModel, ...]):
        return tuple(gram_merge(x, y, k) for x, y, k in zip(a, b, self.ks, strict=True))
