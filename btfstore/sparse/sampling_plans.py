"""Sparse sampling plans: Algorithm 1 of Den Brok et al. (after Matusik et al.), and baselines.

A plan is a list of measured (light, view) direction pairs; its measurement
matrix ``M`` selects those rows of a basis ``U``. For p x p ABTF bases the
measurement is ``1_{p^2} (x) M``: each measured direction contributes the
``p**2`` consecutive rows of its patch texels (see :mod:`btfstore.sparse.patches`).
That matrix is never formed: ``(1 (x) M) U`` is a gather of whole row groups,
``U.reshape(n_dir, p*p, k)[plan]``.

Algorithm 1 starts from random distinct samples and repeatedly swaps one
sample for a random unmeasured one, keeping the swap if ``kappa(M U)`` does
not increase. kappa is evaluated from the k x k Gram matrix
``G = (M U)^T (M U)`` (``kappa(M U) = sqrt(lambda_max / lambda_min)``), and a
swap *updates* ``G`` by the rows that leave and enter (``O(r k^2)`` for ``r``
rows) instead of recomputing it from the ``n_s p^2 x k`` matrix; ``G`` is
rebuilt from scratch every ``refresh`` accepted swaps to stop drift. The
reported kappa of the final plan is recomputed exactly (SVD of ``M U``).

Devices:

- ``free``: any (light, view) pair costs the same (a gonioreflectometer);
- ``dome``: a camera dome records a view with all of its lights (or a given
  light subset) at once — the plan chooses whole views, its cost is the
  number of views (shots) and it holds ``views x lights`` samples;
- ``pmap7``: the paper's baseline, a 7 x 7 parabolic map (37 directions in
  the disc) mapped to the nearest measured lights and views: ``37^2 = 1369``
  samples on Dome I (fewer where two map directions share a nearest one).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cgstore.formats.errors import NumericalError, ParameterError
from cgstore.formats.progress import Progress, notify

from .kappa_tracking import make_tracker

#: kappa above which a plan is reported as (numerically) rank-deficient.
MAX_KAPPA = 1e8


@dataclass
class PlanReport:
    """Convergence report of Algorithm 1.

    Attributes
    ----------
    steps
        Swaps tried.
    accepted
        Swaps kept (kappa did not increase).
    initial_kappa, final_kappa
        kappa(M U) of the random start and of the result (exact).
    converged
        ``True`` when ``patience`` consecutive swaps brought no relative
        improvement above ``tol`` before the step budget ran out.
    history
        ``(step, kappa)`` after every accepted swap that improved kappa.
    seconds
        Wall time [s].
    """

    steps: int = 0
    accepted: int = 0
    initial_kappa: float = math.inf
    final_kappa: float = math.inf
    converged: bool = False
    history: list[tuple[int, float]] = field(default_factory=list)
    seconds: float = 0.0
    budget: int = 0
    kappa_method: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "budget": self.budget,
            "accepted": self.accepted,
            "initial_kappa": self.initial_kappa,
            "final_kappa": self.final_kappa,
            "converged": self.converged,
            "seconds": self.seconds,
            "kappa_method": self.kappa_method,
        }


@dataclass
class Plan:
    """Measured direction pairs.

    Attributes
    ----------
    light, view
        (n_s,) light and view indices of each sample.
    device
        ``"free"``, ``"dome"``, ``"pmap7"`` or ``"random"``.
    kappa
        kappa(M U) per channel of the basis it was made for (``nan`` unknown).
    report
        Convergence report (optimised plans).
    """

    light: np.ndarray
    view: np.ndarray
    device: str = "free"
    kappa: list[float] = field(default_factory=list)
    report: PlanReport | None = None

    def __post_init__(self) -> None:
        self.light = np.asarray(self.light, np.int64).ravel()
        self.view = np.asarray(self.view, np.int64).ravel()
        if self.light.shape != self.view.shape:
            raise ParameterError(
                f"plan: {self.light.size} light indices but {self.view.size} view indices"
            )

    @property
    def n_samples(self) -> int:
        return int(self.light.size)

    @property
    def shots(self) -> int:
        """Acquisition steps: distinct views on a dome, samples otherwise."""
        return int(np.unique(self.view).size) if self.device == "dome" else self.n_samples

    @property
    def condition_number(self) -> float:
        """kappa on the first channel (the one plans are optimised for by default)."""
        return float(self.kappa[0]) if self.kappa else float("nan")

    def direction_index(self, n_view: int) -> np.ndarray:
        """(n_s,) direction-pair index ``light * n_view + view`` (the ABRDF row of one channel)."""
        return self.light * int(n_view) + self.view

    def attributes(self, channel: int = 0) -> dict[str, Any]:
        """Attributes stored with a basis channel (``condition_number`` = its own kappa)."""
        kappa = self.kappa[channel] if channel < len(self.kappa) else float("nan")
        out: dict[str, Any] = {
            "condition_number": float(kappa),
            "plan_device": self.device,
            "plan_kappa": np.asarray(self.kappa or [np.nan], np.float64),
        }
        if self.report is not None:
            r = self.report
            out.update(
                plan_steps=int(r.steps),
                plan_budget=int(r.budget),
                plan_accepted=int(r.accepted),
                plan_initial_kappa=float(r.initial_kappa),
                plan_converged=int(r.converged),
            )
        return out

    @classmethod
    def from_attributes(
        cls, sample_row: np.ndarray, n_view: int, attrs: Sequence[dict[str, Any]]
    ) -> Plan:
        """Rebuild a plan stored by :func:`btfstore.sparse.linear_models.write_model`."""
        sample_row = np.asarray(sample_row, np.int64)
        a = attrs[0] if attrs else {}
        kappa = [float(x.get("condition_number", np.nan)) for x in attrs]
        report = None
        if "plan_steps" in a:
            report = PlanReport(
                steps=int(a["plan_steps"]),
                budget=int(a.get("plan_budget", 0)),
                accepted=int(a.get("plan_accepted", 0)),
                initial_kappa=float(a.get("plan_initial_kappa", np.nan)),
                final_kappa=kappa[0] if kappa else float("nan"),
                converged=bool(int(a.get("plan_converged", 0))),
            )
        return cls(
            sample_row // n_view,
            sample_row % n_view,
            str(a.get("plan_device", "free")),
            kappa,
            report,
        )

    def angles_deg(
        self,
        light_theta: np.ndarray,
        light_phi: np.ndarray,
        view_theta: np.ndarray,
        view_phi: np.ndarray,
    ) -> np.ndarray:
        """(n_s, 4) ``theta_l, phi_l, theta_v, phi_v`` of each sample [deg]."""
        return np.degrees(
            np.stack(
                [
                    np.asarray(light_theta)[self.light],
                    np.asarray(light_phi)[self.light],
                    np.asarray(view_theta)[self.view],
                    np.asarray(view_phi)[self.view],
                ],
                axis=1,
            )
        )

    def export_angles(
        self, path: str | os.PathLike, model: Any, *, overwrite: bool = False
    ) -> None:
        """Write the samples as CSV: ``light,view,theta_l_deg,phi_l_deg,theta_v_deg,phi_v_deg``."""
        from cgstore.formats.store import atomic_file

        ang = self.angles_deg(model.light_theta, model.light_phi, model.view_theta, model.view_phi)
        with atomic_file(path, overwrite=overwrite) as tmp:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write("light,view,theta_l_deg,phi_l_deg,theta_v_deg,phi_v_deg\n")
                for (li, vi), row in zip(zip(self.light, self.view, strict=True), ang, strict=True):
                    f.write(f"{li},{vi}," + ",".join(f"{v:.6f}" for v in row) + "\n")


# --------------------------------------------------------------------------- kappa


def row_groups(U: np.ndarray, patch_size: int) -> np.ndarray:
    """View ``U`` (n_dir * p**2, k) as (n_dir, p**2, k): the rows each direction pair measures."""
    p2 = int(patch_size) ** 2
    n, k = U.shape
    if n % p2:
        raise ParameterError(f"basis has {n} rows, not a multiple of p^2 = {p2}")
    return U.reshape(n // p2, p2, k)


def measured_rows(U: np.ndarray, directions: np.ndarray, patch_size: int = 1) -> np.ndarray:
    """``(1_{p^2} (x) M) U`` without the Kronecker product: (n_s * p**2, k)."""
    A = row_groups(U, patch_size)[np.asarray(directions, np.int64)]
    return A.reshape(-1, U.shape[1])


def kappa_exact(MU: np.ndarray) -> float:
    """2-norm condition number ``s_max / s_min`` of a tall matrix (``inf`` if rank-deficient)."""
    if MU.shape[0] < MU.shape[1]:
        return math.inf
    s = np.linalg.svd(np.asarray(MU, np.float64), compute_uv=False)
    if s.size == 0 or s[-1] <= s[0] * np.finfo(np.float64).eps * max(MU.shape):
        return math.inf
    return float(s[0] / s[-1])


def plan_kappa(U: np.ndarray, directions: np.ndarray, patch_size: int = 1) -> float:
    """kappa((1_{p^2} (x) M) U) of a plan's direction-pair indices on a basis (exact)."""
    return kappa_exact(measured_rows(U, directions, patch_size))


def model_kappa(model: Any, plan: Plan, *, rank: int | None = None) -> list[float]:
    """kappa per channel of a plan on a :class:`~btfstore.sparse.linear_models.LinearModel`.

    Also the cross-cluster check: a plan optimised for one cluster, evaluated
    on another cluster's model.
    """
    d = plan.direction_index(model.n_view)
    return [plan_kappa(model.basis(c, rank), d, model.patch_size) for c in range(len(model.bases))]


def minimum_samples(rank: int, patch_size: int = 1) -> int:
    """Fewest direction pairs that can determine ``rank`` coefficients: ``ceil(rank / p^2)``."""
    return -(-int(rank) // (int(patch_size) ** 2))


def check_sample_count(n_samples: int, rank: int, patch_size: int = 1) -> None:
    """Raise :class:`ParameterError` when ``n_samples`` pairs cannot determine the basis."""
    need = minimum_samples(rank, patch_size)
    if n_samples < need:
        raise ParameterError(
            f"{n_samples} samples cannot determine {rank} basis coefficients with patch size "
            f"{patch_size}: the minimum is ceil({rank} / {patch_size}^2) = {need} samples "
            "(more for a robust reconstruction); lower --rank or raise --samples"
        )


# --------------------------------------------------------------------------- Algorithm 1


def optimise_plan(
    U: np.ndarray,
    n_samples: int,
    *,
    n_light: int,
    n_view: int,
    patch_size: int = 1,
    device: str = "free",
    lights: Sequence[int] | None = None,
    steps: int = 2000,
    patience: int | None = None,
    tol: float = 1e-9,
    refresh: int = 200,
    seed: int = 0,
    kappa_method: str = "auto",
    dense_max: int = 64,
    init: Plan | None = None,
    progress: Progress | None = None,
) -> Plan:
    """Algorithm 1: random single-sample swaps kept when kappa(M U) does not increase.

    Parameters
    ----------
    U
        (n_light * n_view * p**2, k) basis (orthonormal columns), rows
        ``(light, view, py, px)``.
    n_samples
        Direction pairs to measure (``dome``: rounded up to whole views).
    n_light, n_view
        Directions of the sampling.
    patch_size
        p of an ABTF basis (1: ABRDFs).
    device
        ``"free"`` (any pair) or ``"dome"`` (whole views with ``lights``).
    lights
        Light indices recorded with each view on a dome (default all).
    steps
        Step budget (swaps tried).
    patience
        Stop after this many swaps without a relative improvement above
        ``tol`` (default ``max(200, 2 * units)``): the convergence test.
    refresh
        Rebuild the Gram matrix (and inverse) from scratch after this many
        accepted swaps.
    kappa_method
        ``"dense"`` (all eigenvalues of the updated Gram matrix, O(k^3) per
        step), ``"spectral"`` (exact eigenvalue counts on the last
        eigendecomposition plus the kept swaps, O(r k^2) per step),
        ``"woodbury"`` (Woodbury-updated inverse + warm-started Lanczos; kept
        for comparison) or ``"auto"`` (dense up to ``dense_max`` vectors or for
        swaps of many rows, spectral otherwise); see
        :mod:`btfstore.sparse.kappa_tracking`.
    seed
        Seed of the :class:`numpy.random.Generator`.
    init
        Start from this plan instead of a random one (``free`` device; e.g.
        the pmap7 baseline); its sample count replaces ``n_samples``.
    progress
        Optional :class:`~formats.progress.Progress`: an event every 50 steps
        (``advance`` 50, ``total`` the step budget, ``value`` kappa).

    Returns
    -------
    Plan
        With its :class:`PlanReport`; ``kappa[0]`` is the exact kappa on ``U``.

    Raises
    ------
    ParameterError
        Too few samples for the basis (the message names the minimum), or an
        unknown device.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> U, _ = np.linalg.qr(rng.standard_normal((36, 5)))
    >>> plan = optimise_plan(U, 6, n_light=6, n_view=6, steps=300, seed=1)
    >>> plan.n_samples, plan.report.final_kappa <= plan.report.initial_kappa
    (6, True)
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    U = np.asarray(U, np.float64)
    k = U.shape[1]
    A = row_groups(U, patch_size)  # (n_dir, p^2, k)
    n_dir = n_light * n_view
    if A.shape[0] != n_dir:
        raise ParameterError(
            f"basis has {A.shape[0]} direction pairs, expected {n_light} x {n_view}"
        )
    if init is not None and device != "free":
        raise ParameterError("a start plan (init) is only supported for the free device")
    if device == "free":
        units = np.arange(n_dir)[:, None]  # (n_units, directions per unit)
        n_units = int(n_samples) if init is None else init.n_samples
    elif device == "dome":
        li = np.arange(n_light) if lights is None else np.asarray(lights, np.int64)
        units = li[None, :] * n_view + np.arange(n_view)[:, None]  # view v -> its lights
        n_units = -(-int(n_samples) // li.size)
    else:
        raise ParameterError(f"unknown device {device!r}; use 'free', 'dome' (or pmap7_plan)")
    per_unit = units.shape[1]
    check_sample_count(n_units * per_unit, k, patch_size)
    if n_units > units.shape[0]:
        raise ParameterError(
            f"{n_units} {'views' if device == 'dome' else 'samples'} requested but only "
            f"{units.shape[0]} exist"
        )

    def unit_rows(u: int) -> np.ndarray:
        return A[units[u]].reshape(-1, k)

    def gram(chosen: np.ndarray) -> np.ndarray:
        R = A[units[chosen].ravel()].reshape(-1, k)
        return R.T @ R

    if init is None:
        chosen = rng.choice(units.shape[0], size=n_units, replace=False)
    else:
        chosen = np.unique(init.direction_index(n_view))
        if chosen.size != n_units:
            raise ParameterError("the start plan measures some (light, view) pair twice")
    in_plan = np.zeros(units.shape[0], bool)
    in_plan[chosen] = True

    def new_tracker():
        return make_tracker(
            gram(chosen), kappa_method, rows_per_swap=per_unit * A.shape[1], dense_max=dense_max
        )

    tracker = new_tracker()
    score = tracker.score
    report = PlanReport(
        initial_kappa=kappa_exact(measured_rows(U, units[chosen].ravel(), patch_size))
    )
    report.budget = int(steps)
    patience = int(patience or max(200, 2 * n_units))
    since = 0
    free_units = units.shape[0] - n_units
    step = 0
    for step in range(1, int(steps) + 1):
        if free_units == 0:
            break
        i = int(rng.integers(n_units))
        new = int(rng.integers(units.shape[0]))
        while in_plan[new]:
            new = int(rng.integers(units.shape[0]))
        s_new = tracker.propose(unit_rows(int(chosen[i])), unit_rows(new), bound=score)
        if s_new <= score:
            improved = s_new[0] < score[0] or s_new[1] < score[1] * (1 - tol)
            in_plan[chosen[i]] = False
            in_plan[new] = True
            chosen[i] = new
            tracker.accept(s_new)
            score = s_new
            report.accepted += 1
            if report.accepted % max(refresh, 1) == 0:  # drift control
                tracker = new_tracker()
                score = tracker.score
            if improved:
                since = 0
                report.history.append((step, score[1]))
            else:
                since += 1
        else:
            since += 1
        if step % 50 == 0:
            message = f"step {step}: kappa {score[1]:.4g}"
            notify(progress, message, advance=50, total=steps, value=score[1])
        if since >= patience:
            report.converged = True
            break
    report.steps = step
    report.kappa_method = tracker.name
    dirs = units[np.sort(chosen)].ravel()
    report.final_kappa = kappa_exact(measured_rows(U, dirs, patch_size))
    report.seconds = time.perf_counter() - t0
    return Plan(dirs // n_view, dirs % n_view, device, [report.final_kappa], report)


def random_plan(n_samples: int, *, n_light: int, n_view: int, seed: int = 0) -> Plan:
    """``n_samples`` distinct random direction pairs (Algorithm 1's start)."""
    rng = np.random.default_rng(seed)
    d = np.sort(rng.choice(n_light * n_view, size=int(n_samples), replace=False))
    return Plan(d // n_view, d % n_view, "random")


def parabolic_map_directions(grid: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Directions [rad] of the cell centres of a ``grid x grid`` parabolic map inside the disc.

    A parabolic map point ``(u, v)``, ``u^2 + v^2 <= 1``, is the direction
    ``(2u, 2v, 1 - u^2 - v^2) / (1 + u^2 + v^2)``. The 7 x 7 map has 37 cells
    whose centres lie in the disc.

    Examples
    --------
    >>> theta, phi = parabolic_map_directions(7)
    >>> theta.size, round(float(np.degrees(theta.min())), 1)
    (37, 0.0)
    """
    c = (np.arange(grid) + 0.5) / grid * 2.0 - 1.0
    u, v = np.meshgrid(c, c, indexing="ij")
    r2 = u**2 + v**2
    inside = r2 <= 1.0 + 1e-12
    u, v, r2 = u[inside], v[inside], r2[inside]
    d = np.stack([2 * u, 2 * v, 1 - r2], axis=1) / (1 + r2)[:, None]
    theta = np.arccos(np.clip(d[:, 2], -1.0, 1.0))
    phi = np.arctan2(d[:, 1], d[:, 0])
    return theta, phi


def pmap_plan(
    light_theta: np.ndarray,
    light_phi: np.ndarray,
    view_theta: np.ndarray,
    view_phi: np.ndarray,
    *,
    grid: int = 7,
) -> Plan:
    """The paper's baseline: a parabolic-map sampling mapped to the nearest measured directions.

    Every (light, view) pair of the distinct nearest lights and views is
    measured: ``37 x 37 = 1369`` samples for a 7 x 7 map on Dome I.
    """
    from cgstore.btfstore.sampling import Sampling, nearest_directions

    theta, phi = parabolic_map_directions(grid)
    li = np.unique(nearest_directions(Sampling("l", light_theta, light_phi), theta, phi))
    vi = np.unique(nearest_directions(Sampling("v", view_theta, view_phi), theta, phi))
    ll, vv = np.meshgrid(li, vi, indexing="ij")
    return Plan(ll.ravel(), vv.ravel(), f"pmap{grid}")


def plan_for_model(
    model: Any,
    n_samples: int | None = None,
    *,
    device: str = "free",
    channel: int = 0,
    rank: int | None = None,
    **options: Any,
) -> Plan:
    """Make a plan for a :class:`~.linear_models.LinearModel` and report kappa per channel.

    ``device="pmap7"`` builds the baseline (``n_samples`` ignored); ``"free"``
    and ``"dome"`` run :func:`optimise_plan` on channel ``channel``.
    """
    if device.startswith("pmap"):
        grid = int(device[4:] or 7)
        plan = pmap_plan(
            model.light_theta, model.light_phi, model.view_theta, model.view_phi, grid=grid
        )
    else:
        if n_samples is None:
            raise ParameterError("an optimised plan needs a sample count (--samples)")
        plan = optimise_plan(
            model.basis(channel, rank),
            int(n_samples),
            n_light=model.n_light,
            n_view=model.n_view,
            patch_size=model.patch_size,
            device=device,
            **options,
        )
    plan.kappa = model_kappa(model, plan, rank=rank)
    return plan


def require_well_posed(kappa: float, *, limit: float = MAX_KAPPA, what: str = "plan") -> None:
    """Raise :class:`NumericalError` when kappa(M U) exceeds ``limit`` (rank-deficient plan)."""
    if not kappa <= limit:
        raise NumericalError(
            f"{what}: kappa(M U) = {kappa:.3g} exceeds {limit:.3g}; the plan has duplicated or "
            "nearly collinear rows and the basis cannot be determined from it — optimise the "
            "plan (`cgstore btf plan`), add samples or lower the rank"
        )
