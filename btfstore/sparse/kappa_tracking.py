"""kappa(M U) under row swaps, updated rather than recomputed (the inner loop of Algorithm 1).

With ``G = (M U)^T (M U)`` (k x k), ``kappa(M U) = sqrt(lambda_max(G) / lambda_min(G))``.
A swap replaces the ``r`` rows of one measured unit by ``r`` others:
``G' = G + W^T D W`` with ``W`` the 2r rows and ``D = diag(+1..., -1...)``.

- :class:`DenseKappa` updates ``G`` (``O(r k^2)``) and takes all eigenvalues
  of ``G'`` (``O(k^3)``); exact, robust for rank-deficient ``G``, best for
  small k.
- :class:`SpectralKappa` (the default) keeps the eigendecomposition
  ``G = V diag(lam) V^T`` and the swaps kept since it was taken, as columns
  ``Y = V^T W^T``; a proposal's extreme eigenvalues come from exact
  eigenvalue counts of ``diag(lam) + Y T Y^T`` (:mod:`btfstore.sparse.eigen_counts`),
  ``O(r k^2)`` for ``Y`` plus ``O(k m^2)`` per count (``m`` columns, a few
  dozen counts), and ``G`` is decomposed again (``O(k^3)``) only after
  enough kept swaps make ``m`` large. No iteration that may stall, and
  rank-deficient ``G`` is scored like the dense tracker does.
- :class:`InverseKappa` also keeps ``G^-1`` and updates it with the Woodbury
  identity, ``G'^-1 = G^-1 - Y S^-1 Y^T`` (``Y = G^-1 W^T``,
  ``S = D + W Y``, 2r x 2r). Both extreme eigenvalues come from Lanczos
  (ARPACK) on the *implicit* updated operators, warm-started from the last
  accepted eigenvectors: ``lambda_max(G')`` and
  ``lambda_min(G') = 1 / lambda_max(G'^-1)``, so a proposal costs
  ``O(r k^2)`` plus a few dozen ``O(k^2)`` products instead of ``O(k^3)``;
  the matrices are only changed when a swap is kept.

Scores are ``(n_zero, kappa)`` tuples compared lexicographically: a
rank-deficient ``G`` (``n_zero`` numerically zero eigenvalues) is worse than
any full-rank one, so Algorithm 1 also climbs out of singular starts.
"""

from __future__ import annotations

import math

import numpy as np

Score = tuple[int, float]


def gram_score(G: np.ndarray) -> Score:
    """(number of numerically zero eigenvalues, kappa of the rest) of a Gram matrix (dense)."""
    lam = np.linalg.eigvalsh(G)
    top = lam[-1]
    if top <= 0:
        return (lam.size, math.inf)
    floor = top * np.finfo(np.float64).eps * lam.size * 4
    bad = int(np.count_nonzero(lam <= floor))
    return (bad, float(math.sqrt(top / lam[bad]))) if bad < lam.size else (bad, math.inf)


class DenseKappa:
    """Exact kappa from all eigenvalues of the updated Gram matrix."""

    name = "dense"

    def __init__(self, G: np.ndarray) -> None:
        self.reset(G)

    def reset(self, G: np.ndarray) -> None:
        self.G = np.array(G, np.float64)
        self.score = gram_score(self.G)
        self._pending: np.ndarray | None = None

    def propose(
        self, old_rows: np.ndarray, new_rows: np.ndarray, bound: Score | None = None
    ) -> Score:
        """Exact score of the swap (``bound`` is not used)."""
        self._pending = self.G - old_rows.T @ old_rows + new_rows.T @ new_rows
        return gram_score(self._pending)

    def accept(self, score: Score) -> None:
        assert self._pending is not None
        self.G, self.score, self._pending = self._pending, score, None


class InverseKappa:
    """kappa from Lanczos on implicitly updated ``G`` and ``G^-1`` (Woodbury), warm-started.

    Parameters
    ----------
    G
        Full-rank Gram matrix (raises ``numpy.linalg.LinAlgError`` otherwise).
    tol
        Relative accuracy of the Lanczos eigenvalues.
    """

    name = "woodbury-lanczos"

    def __init__(self, G: np.ndarray, *, tol: float = 1e-10) -> None:
        self.tol = tol
        self.reset(G)

    def reset(self, G: np.ndarray) -> None:
        from scipy.linalg import cho_factor, cho_solve

        self.G = np.array(G, np.float64)
        k = self.G.shape[0]
        factor = cho_factor(self.G, lower=True)  # LinAlgError if not positive definite
        self.Ginv = cho_solve(factor, np.eye(k))
        self.Ginv = (self.Ginv + self.Ginv.T) / 2
        rng = np.random.default_rng(0)
        self._v_max = rng.standard_normal(k)
        self._v_min = rng.standard_normal(k)
        lam_max, self._v_max = self._top(lambda x: self.G @ x, self._v_max)
        lam_inv, self._v_min = self._top(lambda x: self.Ginv @ x, self._v_min)
        self.score = self._score(lam_max, lam_inv)
        self._pending: tuple | None = None

    def _top(self, matvec, v0: np.ndarray) -> tuple[float, np.ndarray]:
        from scipy.sparse.linalg import LinearOperator, eigsh

        k = v0.size
        if k <= 2:  # ARPACK needs k > 2; tiny problems are solved directly
            M = np.column_stack([matvec(e) for e in np.eye(k)])
            lam, vec = np.linalg.eigh((M + M.T) / 2)
            return float(lam[-1]), vec[:, -1]
        op = LinearOperator((k, k), matvec=matvec, dtype=np.float64)
        _, vec = eigsh(op, k=1, which="LA", v0=v0, tol=self.tol, ncv=min(k, 20))
        v = vec[:, 0]
        # The Rayleigh quotient of the Ritz vector: its error is quadratic in the vector's,
        # where ARPACK's own Ritz value drifts by ~1e-6 once rounding makes the operator
        # slightly non-symmetric.
        return float(v @ matvec(v) / (v @ v)), v

    @staticmethod
    def _score(lam_max: float, lam_inv: float) -> Score:
        if not (lam_inv > 0 and lam_max > 0) or lam_max * lam_inv > 1e30:
            return (1, math.inf)
        return (0, float(math.sqrt(lam_max * lam_inv)))

    def propose(
        self, old_rows: np.ndarray, new_rows: np.ndarray, bound: Score | None = None
    ) -> Score:
        """Exact score of the swap (``bound`` is not used)."""
        W = np.vstack([new_rows, old_rows])
        d = np.r_[np.ones(len(new_rows)), -np.ones(len(old_rows))]
        Y = self.Ginv @ W.T  # (k, 2r)
        S = np.diag(d) + W @ Y
        try:
            Sinv = np.linalg.inv((S + S.T) / 2)  # symmetric in exact arithmetic: keep it so
        except np.linalg.LinAlgError:
            self._pending = None
            return (1, math.inf)
        G, Ginv = self.G, self.Ginv
        lam_max, v_max = self._top(lambda x: G @ x + W.T @ (d * (W @ x)), self._v_max)
        lam_inv, v_min = self._top(lambda x: Ginv @ x - Y @ (Sinv @ (Y.T @ x)), self._v_min)
        self._pending = (W, d, Y, Sinv, v_max, v_min)
        return self._score(lam_max, lam_inv)

    def accept(self, score: Score) -> None:
        assert self._pending is not None
        W, d, Y, Sinv, v_max, v_min = self._pending
        self.G = self.G + W.T @ (d[:, None] * W)
        self.Ginv = self.Ginv - Y @ Sinv @ Y.T
        self._v_max, self._v_min = v_max, v_min
        self.score, self._pending = score, None


class SpectralKappa:
    """kappa from exact eigenvalue counts on ``eig(G)`` plus the kept swaps (see module doc).

    Parameters
    ----------
    G
        Gram matrix (any rank).
    rtol
        Relative accuracy of the two extreme eigenvalues (bisection on counts).
    max_columns
        Decompose ``G`` again once the kept swaps' columns would exceed this
        many (default ``max(24, 4 r)`` for ``r`` rows per swap).
    """

    name = "spectral"

    def __init__(
        self, G: np.ndarray, *, rtol: float = 1e-13, max_columns: int | None = None
    ) -> None:
        self.rtol = float(rtol)
        self.max_columns = max_columns
        self.reset(G)

    def reset(self, G: np.ndarray) -> None:
        self.G = np.array(G, np.float64)
        self.lam, self.V = np.linalg.eigh(self.G)
        k = self.G.shape[0]
        self.Y = np.zeros((k, 0))
        self.t = np.zeros(0)
        self.score = self._score(self.Y, self.t)
        self._pending: tuple | None = None

    def _score(self, Y: np.ndarray, t: np.ndarray, bound: Score | None = None) -> Score:
        from .eigen_counts import extreme_eigenvalues

        kb = bound[1] if bound is not None and bound[0] == 0 and math.isfinite(bound[1]) else 0.0
        lam_max, n_zero, low, exact = extreme_eigenvalues(self.lam, Y, t, self.rtol, kb)
        if not exact:  # proved worse than the bound: a lower bound of the score
            return (0, float(math.sqrt(lam_max / low)))
        if n_zero >= self.lam.size or not low > 0:
            return (int(n_zero), math.inf)
        return (int(n_zero), float(math.sqrt(lam_max / low)))

    def propose(
        self, old_rows: np.ndarray, new_rows: np.ndarray, bound: Score | None = None
    ) -> Score:
        """Score of the swap; with ``bound``, a score above ``bound`` may be a lower bound only."""
        W = np.vstack([new_rows, old_rows])
        d = np.r_[np.ones(len(new_rows)), -np.ones(len(old_rows))]
        Z = W @ self.V  # (2r, k): rows V^T w
        Y = np.ascontiguousarray(np.hstack([self.Y, Z.T]))
        t = np.r_[self.t, d]
        self._pending = (W, d, Y, t)
        return self._score(Y, t, bound)

    def accept(self, score: Score) -> None:
        assert self._pending is not None
        W, d, Y, t = self._pending
        self.G = self.G + W.T @ (d[:, None] * W)
        cap = self.max_columns or max(24, 2 * len(d))
        if Y.shape[1] + len(d) > cap:
            self.reset(self.G)  # the next proposal would carry too many columns
            return
        self.Y, self.t = Y, t
        self.score, self._pending = score, None


class JointKappa:
    """kappa of the joint system: one plan measuring several channels' bases, scored by the worst.

    A plan's samples are images holding every channel, so one ``M`` serves each
    channel's basis ``U_c``; this tracker scores a plan by the largest
    ``(n_zero, kappa(M U_c))`` over the channels (lexicographic). A proposal
    stops at the first channel whose score exceeds ``bound`` (then the joint
    score does too, and the swap is rejected).

    Parameters
    ----------
    trackers
        One tracker per channel (any of the classes above).
    """

    def __init__(self, trackers: list) -> None:
        self.trackers = list(trackers)
        self.name = "joint max of " + "/".join(sorted({t.name for t in self.trackers}))
        self.score = max(t.score for t in self.trackers)

    def propose(self, old_rows: list, new_rows: list, bound: Score | None = None) -> Score:
        """Worst channel's score of the swap (rows per channel); may stop early above ``bound``."""
        worst: Score = (0, 0.0)
        self._scores: list[Score] = []
        for tracker, old, new in zip(self.trackers, old_rows, new_rows, strict=True):
            s = tracker.propose(old, new, bound=bound)
            self._scores.append(s)
            worst = max(worst, s)
            if bound is not None and s > bound:
                break
        return worst

    def accept(self, score: Score) -> None:
        if len(self._scores) != len(self.trackers):
            raise RuntimeError("JointKappa.accept: the last proposal stopped early")
        for tracker, s in zip(self.trackers, self._scores, strict=True):
            tracker.accept(s)
        self.score = score


def make_tracker(
    G: np.ndarray,
    method: str = "auto",
    *,
    rows_per_swap: int = 1,
    dense_max: int = 64,
):
    """A kappa tracker for ``G``.

    ``method`` is ``"dense"``, ``"spectral"``, ``"woodbury"`` or ``"auto"``:
    dense for ``k <= dense_max`` or ``k < 100 m`` (``m = 2 r`` columns per
    swap: counting costs ``O(k m^2)`` a count, the eigensolver ``O(k^3)``);
    spectral otherwise. Measured (``benchmarks/btf_sparse.py``, 200 steps):
    spectral 3.3x faster than dense at k = 800, m = 2; dense 1.7x faster at
    k = 400, m = 18 (3 x 3 ABTFs) and about equal at k = 256, m = 2.
    """
    k = G.shape[0]
    m = 2 * int(rows_per_swap)
    if method == "dense" or (method == "auto" and (k <= dense_max or k < 100 * m)):
        return DenseKappa(G)
    if method in ("auto", "spectral"):
        return SpectralKappa(G)
    if method != "woodbury":
        raise ValueError(f"unknown kappa method {method!r}; use auto, dense, spectral or woodbury")
    return InverseKappa(G)  # LinAlgError for a singular G
