"""EM-PCA (Roweis 1997) streaming over the column blocks of a stored BTF matrix.

The model is ``B ~= C X`` with ``C`` (n rows x q) and ``X`` (q x m texels).
One iteration is one pass over the column blocks ``B_b``, both EM steps in the
same block visit:

- E-step, per block: ``X_b = (C^T C)^-1 C^T B_b`` (``C`` is kept orthonormal,
  so ``X_b = C^T B_b``);
- M-step, from sums over blocks: ``C_new = (sum_b B_b X_b^T) (sum_b X_b X_b^T)^-1``.

Only the small sums ``Y = sum_b B_b X_b^T`` (n x q) and ``G = sum_b X_b X_b^T``
(q x q), accumulated in float64, leave a block; the two large products run in
``compute_dtype`` (float32 halves their cost). Memory is bounded by one block
plus the model.

Start: by default one randomized range-finder pass (Halko, Martinsson and
Tropp 2011) ``Y_0 = B Omega`` with a Gaussian ``Omega`` (m x q, drawn per block
from ``(seed, y0)``, so every runner draws the same) gives ``C = orth(Y_0)``,
already close to the dominant subspace; ``init="random"`` starts from a random
orthonormal ``C`` without that pass.

Extraction (Rayleigh-Ritz over the last ``window`` iterates): the iterates'
``X_i`` span a block Krylov space of ``B^T B``, and ``B X_i^T = Y_i`` is known,
as are ``X_i X_i^T = G_i`` and the cross terms ``X_i X_j^T = Y_i^T C_j``. So the
truncated SVD of ``B`` restricted to ``Z = [X_i^T ...]`` (the rank-k part of
``B P_Z``) is computed from the n x (window q) matrix
``[Y_i ...] (Z^T Z)^(-1/2)`` without touching the data again or storing any
``X``. Its leading q left singular vectors are the next ``C`` (the M-step,
improved). ``window=1`` is plain EM (a block power iteration); the default 2
converges much faster per pass at the same cost per pass (see the
benchmark), and the errors only go down from pass to pass.

``q = k + oversample`` (extra columns speed up convergence of the k wanted
ones).

Stopping rule (the stated tolerance): after pass ``i`` the rank-k residual
``e_i^2 = ||B||_F^2 - sum_{j<=k} s_j^2`` of the extracted model is known (an upper
bound of the projection error of ``U``); iteration stops when
``(e_{i-1}^2 - e_i^2) <= tol * e_i^2`` (the squared error improves by less than
the fraction ``tol``), or after ``max_iter`` EM passes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cgstore.formats.errors import NumericalError, where
from cgstore.formats.progress import Progress, notify

from .matrix import BTFMatrix, prepared

#: Default EM iterations: with the range-finder start and the 2-iterate Rayleigh-Ritz window,
#: 2 iterations (4 passes with V) reach 1.0019-1.0034x the Eckart-Young optimum at k = 64, 128
#: and 200 on a 22801 x 1024 Dome I BTF (3: 1.0001-1.0004x in 5 passes; 1: 1.03-1.04x; the old
#: default ``tol=1e-4, max_iter=30`` took 7 passes for 1.0000x); see benchmarks/btf_compression.py.
DEFAULT_MAX_ITER = 2
#: Default dtype of the block products: float32 halves their cost, the sums stay float64.
DEFAULT_COMPUTE_DTYPE = "float32"

#: Channel groups: channel indices per group, or ``None`` for one group of all rows.
Groups = tuple[tuple[int, ...], ...] | None


@dataclass
class SVDResult:
    """A truncated SVD ``B ~= U diag(S) V`` (plus ``mean`` per row when centred).

    Attributes
    ----------
    U
        (n, k) float64, orthonormal columns (eigen-ABRDFs).
    S
        (k,) float64 singular values, descending.
    V
        (k, m) float64 unit rows (eigen-textures), or ``None`` when not requested.
    mean
        (n,) row means of a centred model, else ``None``.
    relative_error
        ``||B - U U^T B||_F / ||B||_F`` (of the centred data when centred).
        EM-PCA without ``V``: the bound its extraction gives (the error of
        the rank-k model it found, >= that projection error, equal at
        convergence); with ``V`` (or merging) the projection error itself.
    iterations
        EM iterations (0 for merging).
    passes
        Passes over the data, including the V pass.
    converged
        Whether the stopping tolerance was met (merging: always ``True``).
    history
        Relative error after each pass.
    squared_norm
        ``||B||_F^2`` (of the centred data when centred).
    read_plan
        How the stored layout was read (:class:`formats.layout.ReadPlan` as a
        dict: aligned blocks, chunk-aligned bands or a scratch rechunk).
    """

    U: np.ndarray
    S: np.ndarray
    V: np.ndarray | None = None
    mean: np.ndarray | None = None
    relative_error: float = float("nan")
    iterations: int = 0
    passes: int = 0
    converged: bool = True
    history: list[float] = field(default_factory=list)
    squared_norm: float = float("nan")
    read_plan: dict[str, Any] | None = None


def t_matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A^T B`` for tall ``A`` and ``B`` (long inner dimension, small result), as ``(B^T A)^T``.

    The same product; OpenBLAS runs the ``A^T B`` form up to 15x slower with
    two threads on a busy 2-core machine (22801-row operands, measured).
    """
    return (B.T @ A).T


def split_groups(B: np.ndarray, n_channels: int, groups: Groups) -> list[np.ndarray]:
    """Rows of each channel group of a block whose rows stack (light, view, channel).

    ``groups=None`` is one group of every row (``B`` itself).
    """
    if groups is None:
        return [B]
    B3 = B.reshape(-1, n_channels, B.shape[1])
    return [B3[:, list(g), :].reshape(-1, B.shape[1]) for g in groups]


def em_step(
    matrix: BTFMatrix,
    y0: int,
    y1: int,
    Cs: tuple[np.ndarray | None, ...],
    groups: Groups = None,
    dtype: Any = np.float64,
    norm: bool = True,
) -> tuple[tuple[np.ndarray, np.ndarray, float] | None, ...]:
    """One block's share of an EM iteration, for every channel group from one read.

    Parameters
    ----------
    Cs
        Current orthonormal basis (n_g, q_g) per group; ``None`` for a group
        that has converged (it is skipped).
    groups
        Channel indices (into the matrix's channels) per group, or ``None``.
    norm
        Also sum ``||B_b||_F^2`` (0 otherwise: it is the same every pass).

    Returns
    -------
    tuple
        Per group ``(B_b X_b^T (n_g, q_g), X_b X_b^T (q_g, q_g), ||B_b||_F^2)``,
        all float64, or ``None`` for skipped groups.

    Notes
    -----
    ``X_b^T`` is computed as ``B_b^T C`` (see :func:`t_matmul`).
    """
    parts = split_groups(matrix.read(y0, y1, dtype=dtype), matrix.n_channels, groups)
    out: list[Any] = []
    for B, C in zip(parts, Cs, strict=True):
        if C is None:
            out.append(None)
            continue
        Xt = B.T @ C.astype(dtype, copy=False)
        Y = (B @ Xt).astype(np.float64, copy=False)
        Xt = Xt.astype(np.float64, copy=False)
        norm2 = float(np.einsum("ij,ij->", B, B, dtype=np.float64)) if norm else 0.0
        out.append((Y, Xt.T @ Xt, norm2))
    return tuple(out)


def range_step(
    matrix: BTFMatrix,
    y0: int,
    y1: int,
    qs: tuple[int, ...],
    seed: int,
    groups: Groups = None,
    dtype: Any = np.float64,
) -> tuple[tuple[np.ndarray, np.ndarray, float], ...]:
    """One block's share of the range-finder pass: ``B_b Omega_b`` per channel group.

    ``Omega_b`` (w, q_g) is standard normal, drawn from ``(seed + g, y0)`` so
    that every runner (and a fit of one group alone with ``seed + g``) draws
    the same. Returns per group ``(B_b Omega_b (n_g, q_g), Omega_b^T Omega_b
    (q_g, q_g), ||B_b||_F^2)``, float64.
    """
    parts = split_groups(matrix.read(y0, y1, dtype=dtype), matrix.n_channels, groups)
    out = []
    for g, (B, q) in enumerate(zip(parts, qs, strict=True)):
        omega = np.random.default_rng((seed + g, y0)).standard_normal((B.shape[1], q))
        omega = omega.astype(dtype, copy=False)
        Y = (B @ omega).astype(np.float64, copy=False)
        omega = omega.astype(np.float64, copy=False)
        norm2 = float(np.einsum("ij,ij->", B, B, dtype=np.float64))
        out.append((Y, omega.T @ omega, norm2))
    return tuple(out)


def project_block(
    matrix: BTFMatrix, y0: int, y1: int, Us: tuple[np.ndarray, ...], groups: Groups = None
) -> tuple[np.ndarray, ...]:
    """``U_g^T B_b`` (k_g, w) float64 per group of one block (the V pass)."""
    parts = split_groups(matrix.read(y0, y1), matrix.n_channels, groups)
    return tuple(t_matmul(U, B) for U, B in zip(Us, parts, strict=True))


def residual_block(matrix: BTFMatrix, y0: int, y1: int, U: np.ndarray) -> tuple[float, float]:
    """``||B_b - U U^T B_b||_F^2`` and ``||B_b||_F^2`` of one block (float64)."""
    B = matrix.read(y0, y1)
    R = B - U @ t_matmul(U, B)
    return float(np.einsum("ij,ij->", R, R)), float(np.einsum("ij,ij->", B, B))


#: An iterate of the extraction window: ``(Y_i, G_i, C_i)`` with ``Y_i = B X_i^T``,
#: ``G_i = X_i X_i^T`` and the basis ``C_i`` of its pass (``None`` for the range finder).
Iterate = tuple[np.ndarray, np.ndarray, np.ndarray | None]


def krylov_ritz(window: list[Iterate], cutoff: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Left singular pairs of ``B P_Z``, ``Z = [X_i^T ...]`` over the iterates of ``window``.

    Parameters
    ----------
    window
        Iterates ``(Y_i, G_i, C_i)`` in pass order; ``X_i X_j^T = Y_i^T C_j``
        for ``i < j``, so no ``X`` is needed.
    cutoff
        Each iterate is whitened first (its ``G_i`` becomes I); directions of
        the whitened ``Z^T Z`` with an eigenvalue below ``cutoff`` times the
        largest are dropped (nearly dependent iterates, whose rounding noise
        would otherwise be amplified). EM-PCA uses ``10 eps`` of the block
        products' dtype (float32: 1.2e-6; 1e-10 was measured to lose accuracy
        there), at least 1e-12.

    Returns
    -------
    (U, s)
        ``U`` (n, r) orthonormal, ``s`` (r,) descending, ``r <= window q``:
        ``B P_Z = U diag(s) W^T`` for some orthonormal ``W``.
    """
    n = window[0][0].shape[0]
    # whiten each iterate (G_i = W diag(lam) W^T): its block of Z^T Z becomes I, so the
    # cutoff below measures dependence between iterates, not the spread of singular values
    whiten = []
    for _, G, _ in window:
        lam, W = np.linalg.eigh((G + G.T) / 2)
        good = lam > max(lam[-1] * 1e-13 if lam.size else 0.0, np.finfo(np.float64).tiny)
        whiten.append(W[:, good] / np.sqrt(lam[good]))
    offsets = np.concatenate([[0], np.cumsum([T.shape[1] for T in whiten])]).astype(int)
    if offsets[-1] == 0:
        return np.zeros((n, 0)), np.zeros(0)
    K = np.eye(offsets[-1])
    for i, (Yi, _, _) in enumerate(window):
        a = slice(offsets[i], offsets[i + 1])
        for j in range(i + 1, len(window)):
            b = slice(offsets[j], offsets[j + 1])
            K[a, b] = whiten[i].T @ (Yi.T @ window[j][2]) @ whiten[j]
            K[b, a] = K[a, b].T
    mu, V = np.linalg.eigh(K)
    keep = mu > cutoff * mu[-1]
    M = np.hstack([Y @ Tw for (Y, _, _), Tw in zip(window, whiten, strict=True)])
    M = M @ (V[:, keep] / np.sqrt(mu[keep]))
    Q, R = np.linalg.qr(M)
    Wm, s, _ = np.linalg.svd(R)
    return Q @ Wm, s


def complete_basis(U: np.ndarray, q: int, rng: np.random.Generator) -> np.ndarray:
    """``U`` (n, r) orthonormal extended (r < q) or cut (r > q) to q orthonormal columns.

    New columns are random, orthogonalised twice against ``U`` (directions
    rank-deficient data leaves empty).
    """
    if U.shape[1] >= q:
        return U[:, :q]
    R = rng.standard_normal((U.shape[0], q - U.shape[1]))
    for _ in range(2):
        R -= U @ (U.T @ R)
    return np.hstack([U, _orthonormal(R)])


def _orthonormal(A: np.ndarray) -> np.ndarray:
    Q, _ = np.linalg.qr(A)
    return Q


def reorthonormalise(U: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(U', S')`` with ``U' diag(S') = U diag(S)`` up to a right rotation, U' orthonormal.

    A QR of ``U`` and an SVD of the small ``R diag(S)``: removes the drift
    that products of nearly orthonormal matrices accumulate.
    """
    Q, R = qr_tall(U)
    W, S2, _ = np.linalg.svd(R * S[None, :])
    return Q @ W, S2


def qr_tall(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Thin QR of a tall ``A`` (n, k): CholeskyQR2 where it is safe, Householder otherwise.

    Two rounds of ``R = chol(A^T A)``, ``Q = A R^-1`` are GEMM-bound, about 5x
    faster than LAPACK's Householder QR of a 68403 x 64 block here, and
    orthonormal to rounding for condition numbers up to ~1e7 (Yamamoto et al.
    2015). The result is checked (``||Q^T Q - I||_max < 1e-12``); a failed
    Cholesky or check falls back to :func:`numpy.linalg.qr`.

    Examples
    --------
    >>> A = np.random.default_rng(0).standard_normal((500, 8))
    >>> Q, R = qr_tall(A)
    >>> bool(np.allclose(Q @ R, A) and np.allclose(Q.T @ Q, np.eye(8)))
    True
    """
    from scipy.linalg import solve_triangular

    n, k = A.shape
    if n >= 4 * k and k > 0:
        try:
            R = np.eye(k)
            Q = A
            for _ in range(2):
                Ri = np.linalg.cholesky(t_matmul(Q, Q)).T  # Q^T Q = Ri^T Ri
                Q = solve_triangular(Ri, Q.T, trans="T", check_finite=False).T
                R = Ri @ R
            if np.abs(t_matmul(Q, Q) - np.eye(k)).max() < 1e-12:
                return Q, R
        except np.linalg.LinAlgError:
            pass
    return np.linalg.qr(A)


def _inverse_singular(S: np.ndarray) -> np.ndarray:
    tiny = S <= (S[0] if S.size else 0.0) * 1e-12 + np.finfo(np.float64).tiny
    return np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, S))


def v_pass(
    matrix: BTFMatrix,
    Us: list[np.ndarray],
    Ss: list[np.ndarray],
    runner: Any,
    groups: Groups = None,
) -> list[np.ndarray]:
    """``V_g = diag(1/S_g) U_g^T B_g`` (k_g, m) per group in one pass; zero for S = 0."""
    parts = runner.map(project_block, matrix, matrix.block_ranges(), tuple(Us), groups)
    out = []
    for g, S in enumerate(Ss):
        P = np.concatenate([p[g] for p in parts], axis=1)
        out.append(P * _inverse_singular(S)[:, None])
    return out


def empca(
    matrix: BTFMatrix,
    k: int,
    *,
    oversample: int = 10,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = 1e-4,
    seed: int = 0,
    init: str = "range",
    window: int = 2,
    compute_v: bool = False,
    center: bool = False,
    scheduler: Any = None,
    compute_dtype: Any = DEFAULT_COMPUTE_DTYPE,
    progress: Progress | None = None,
    cache_bytes: int = 512 * 2**20,
    scratch_dir: str | None = None,
) -> SVDResult:
    """Rank-``k`` truncated SVD of a stored BTF matrix by streaming EM-PCA.

    Parameters
    ----------
    matrix
        The stored matrix (see :class:`~btfstore.factorize.matrix.BTFMatrix`).
    k
        Components wanted; capped at ``min(n, m)`` (the result then has fewer).
    oversample
        Extra basis columns carried during the iteration.
    max_iter
        Most EM iterations (= passes over the data); default
        :data:`DEFAULT_MAX_ITER` (<= 1.005x the optimum at the paper's ranks in
        the fewest passes; raise it, with ``tol``, for a converged fit).
    tol
        Stop when the rank-k squared residual improves by less than this
        fraction in one pass (see the module docstring).
    seed
        Seed of the random start (range-finder sketch or initial basis).
    init
        ``"range"`` (default): one range-finder pass ``orth(B Omega)`` starts
        the iteration near the dominant subspace; ``"random"``: a random
        orthonormal basis, no extra pass.
    window
        EM iterates used by the Rayleigh-Ritz extraction (1: plain EM; see the
        module docstring).
    compute_v
        Also compute ``V`` (one more pass).
    center
        Fit the centred model (row means removed; one more pass for the means).
    scheduler
        ``None`` (in-process), a :class:`distributed.Client` or a runner from
        :mod:`btfstore.factorize.distributed`.
    compute_dtype
        dtype of the block products (default float32, half the cost of float64;
        sums are accumulated in float64 either way).
    progress
        Optional :class:`~formats.progress.Progress`: an event per EM pass
        (``advance`` 1, ``value`` the relative error).
    cache_bytes
        Memory budget for keeping the decoded matrix between passes (see
        :func:`empca_groups`); 0 streams every pass from the file.
    scratch_dir
        Folder for a scratch rechunk when the stored layout calls for one (see
        :func:`btfstore.factorize.matrix.prepared`; ``result.read_plan`` says
        what was done).

    Returns
    -------
    SVDResult

    Raises
    ------
    NumericalError
        A block holds NaN/Inf (the message names it) or the iteration breaks down.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from cgstore.formats import store
    >>> from cgstore.formats.schemas import btf
    >>> rng = np.random.default_rng(0)
    >>> refl = rng.random((3, 3, 1, 6, 5)).astype(np.float32)
    >>> p = os.path.join(tempfile.mkdtemp(), "b.h5")
    >>> with store.create(p) as st:
    ...     st.write_dataset("btf/r", btf.from_numpy(refl, [0, 1, 1], [0, 0, 2], [0, 1, 1],
    ...                      [0, 0, 2], channel=["Y"]))
    >>> res = empca(BTFMatrix(p, "btf/r", rows_per_block=2), 3, tol=1e-12, max_iter=200)
    >>> B = refl.reshape(9, 30).astype(float)
    >>> bool(np.allclose(res.S, np.linalg.svd(B, compute_uv=False)[:3]))
    True
    """
    from .distributed import get_runner
    from .matrix import row_means

    runner = get_runner(scheduler)
    passes = 0
    mean = None
    if center:
        mean = row_means(matrix, runner)
        matrix = matrix.with_(center=True, row_mean=mean)
        passes += 1
    (result,) = empca_groups(
        matrix,
        None,
        [k],
        oversample=oversample,
        max_iter=max_iter,
        tol=tol,
        seed=seed,
        init=init,
        window=window,
        compute_v=compute_v,
        scheduler=runner,
        compute_dtype=compute_dtype,
        progress=progress,
        cache_bytes=cache_bytes,
        scratch_dir=scratch_dir,
    )
    result.mean = mean
    result.passes += passes
    return result


def empca_groups(
    matrix: BTFMatrix,
    groups: Groups,
    ranks: list[int] | tuple[int, ...],
    *,
    oversample: int = 10,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = 1e-4,
    seed: int = 0,
    init: str = "range",
    window: int = 2,
    compute_v: bool = False,
    scheduler: Any = None,
    compute_dtype: Any = DEFAULT_COMPUTE_DTYPE,
    progress: Progress | None = None,
    cache_bytes: int = 512 * 2**20,
    scratch_dir: str | None = None,
) -> list[SVDResult]:
    """EM-PCA of several channel groups of one matrix, sharing every pass over the data.

    Each block is read (and range-reduced) once per pass and serves every
    group that has not converged yet; each group has its own rank, random
    start (``seed + g``) and stopping test. With ``groups=None`` there is one
    group of all rows. Parameters as in :func:`empca`; ``progress`` gets an
    event per group and pass (``part`` the group index, ``value`` its relative
    error). When the whole
    decoded matrix fits in ``cache_bytes`` its blocks are kept in memory after
    the first pass (per process; on a cluster, per worker), so the file is
    read once; otherwise every pass streams it. ``cache_bytes=0`` always streams.

    Returns
    -------
    list of SVDResult
        One per group; ``passes`` counts the passes over the data that group
        took part in (the range-finder and V passes included), ``iterations``
        the EM passes.
    """
    from .block_cache import cache_fits
    from .distributed import get_runner

    runner = get_runner(scheduler)
    if init not in ("range", "random"):
        raise ValueError(f"init must be 'range' or 'random', got {init!r}")
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    cached = cache_bytes > 0 and max_iter > 1 and cache_fits(matrix, cache_bytes, compute_dtype)
    if cached:
        matrix = matrix.with_(cache=True)
    # passes that read the file: the first (then the cache) and the V pass, or every one
    reads = (1 if cached else max_iter + (init == "range")) + bool(compute_v)
    with prepared(matrix, reads, scratch_dir=scratch_dir, runner=runner, progress=progress) as (
        matrix,
        plan,
    ):
        try:
            results = _empca_groups(
                matrix,
                groups,
                ranks,
                oversample=oversample,
                max_iter=max_iter,
                tol=tol,
                seed=seed,
                init=init,
                window=window,
                compute_v=compute_v,
                runner=runner,
                compute_dtype=compute_dtype,
                progress=progress,
            )
        finally:
            runner.clear_cache()
    for res in results:
        res.read_plan = plan.as_dict()
    return results


def _empca_groups(
    matrix: BTFMatrix,
    groups: Groups,
    ranks: list[int] | tuple[int, ...],
    *,
    oversample: int,
    max_iter: int,
    tol: float,
    seed: int,
    init: str,
    window: int,
    compute_v: bool,
    runner: Any,
    compute_dtype: Any,
    progress: Progress | None,
) -> list[SVDResult]:
    nl, nv = matrix.shape5[0], matrix.shape5[1]
    sizes = [matrix.shape[0]] if groups is None else [nl * nv * len(g) for g in groups]
    m = matrix.shape[1]
    if len(ranks) != len(sizes):
        raise ValueError(f"{len(ranks)} ranks for {len(sizes)} groups")
    ks = [int(min(k, n, m)) for k, n in zip(ranks, sizes, strict=True)]
    if min(ks) < 1:
        raise ValueError(f"ranks must be >= 1, got {list(ranks)}")
    qs = [int(min(k + max(oversample, 0), n, m)) for k, n in zip(ks, sizes, strict=True)]
    rngs = [np.random.default_rng(seed + g) for g in range(len(ks))]
    # dropping nearly dependent iterates: well above the rounding level of the block products
    cutoff = max(1e-12, 10 * float(np.finfo(np.dtype(compute_dtype)).eps))
    windows: list[list[Iterate]] = [[] for _ in ks]
    results = [
        SVDResult(U=np.zeros((n, k)), S=np.zeros(k), converged=False)
        for n, k in zip(sizes, ks, strict=True)
    ]
    ranges = matrix.block_ranges()
    where_ = where(matrix.path, matrix.group, matrix.variable)
    norms: list[float | None] = [None] * len(ks)  # ||B_g||_F^2, summed in the first pass
    if init == "range":
        sums = runner.map_reduce(range_step, matrix, ranges, tuple(qs), seed, groups, compute_dtype)
        Cs: list[np.ndarray | None] = []
        for g, (Y, G, norm2) in enumerate(sums):
            norms[g] = norm2
            _check_finite(where_, "the range-finder pass", Y, G)
            windows[g].append((Y, G, None))
            results[g].passes += 1
            U, _ = krylov_ritz(windows[g], cutoff)
            Cs.append(complete_basis(U, qs[g], rngs[g]))
    else:
        Cs = [
            _orthonormal(rng.standard_normal((n, q)))
            for rng, n, q in zip(rngs, sizes, qs, strict=True)
        ]
    prev = [np.inf] * len(ks)
    for it in range(1, max_iter + 1):
        if all(C is None for C in Cs):
            break
        first = any(v is None for v in norms)
        sums = runner.map_reduce(em_step, matrix, ranges, tuple(Cs), groups, compute_dtype, first)
        for g, part in enumerate(sums):
            if part is None:
                continue
            Y, G, norm2 = part
            if norms[g] is None:
                norms[g] = norm2
            norm2 = float(norms[g])
            res = results[g]
            res.passes += 1
            res.iterations = it
            _check_finite(where_, f"EM-PCA iteration {it}", Y, G)
            windows[g] = (windows[g] + [(Y, G, Cs[g])])[-window:]
            U, s = krylov_ritz(windows[g], cutoff)
            S = np.zeros(ks[g])
            S[: min(ks[g], s.size)] = s[: ks[g]]
            err2 = max(norm2 - float(np.sum(S**2)), 0.0)
            res.history.append(float(np.sqrt(err2 / norm2)) if norm2 > 0 else 0.0)
            C = complete_basis(U, qs[g], rngs[g])
            res.U, res.S, res.squared_norm = C[:, : ks[g]], S, norm2
            message = f"group {g}: pass {res.passes}, rel. error {res.history[-1]:.4e}"
            notify(progress, message, advance=1, value=res.history[-1], part=g)
            if norm2 == 0.0 or prev[g] - err2 <= tol * err2:
                res.converged = True
                Cs[g] = None
                continue
            prev[g] = err2
            Cs[g] = C
    for res, C in zip(results, Cs, strict=True):
        if res.iterations == 0 and C is not None:  # max_iter = 0: the start basis
            res.U = C[:, : res.S.size]
        res.U, res.S = reorthonormalise(res.U, res.S)
        res.relative_error = res.history[-1] if res.history else float("nan")
    if compute_v:
        Vs = v_pass(matrix, [r.U for r in results], [r.S for r in results], runner, groups)
        for res, V in zip(results, Vs, strict=True):
            set_v(res, V)
    return results


def set_v(res: SVDResult, V: np.ndarray) -> None:
    """Attach ``V`` from a V pass; its ``U^T B = diag(S) V`` gives the exact projection error."""
    res.V = V
    res.passes += 1
    captured = float(np.sum((res.S[:, None] * V) ** 2))
    if res.squared_norm > 0:
        res.relative_error = float(
            np.sqrt(max(res.squared_norm - captured, 0.0) / res.squared_norm)
        )


def _check_finite(location: str, what: str, *arrays: np.ndarray) -> None:
    if not all(np.isfinite(a).all() for a in arrays):
        raise NumericalError(
            f"{location}: {what} produced NaN/Inf (overflow in the block products?)"
        )
