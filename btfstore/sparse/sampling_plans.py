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
- ``dome``: a camera dome whose cameras all record each flash at once (Dome
  I: 151 cameras whose flashes are the lights). The acquisition unit is
  ``unit="light"`` (the default): one flash seen by every camera (or a given
  camera subset), so the plan chooses whole lights, its cost is the number
  of lights (shots) and it holds ``lights x views`` samples.
  ``unit="view"`` chooses whole views with all of their lights instead (a
  camera that records a series of flashes, e.g. a turntable dome with one
  camera arm);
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

from .kappa_tracking import JointKappa, make_tracker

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
    unit
        ``dome``: the acquisition unit, ``"light"`` (one flash, every camera)
        or ``"view"`` (one camera, every flash).
    condition
        What Algorithm 1 minimised: a channel name (its kappa) or ``"max"``
        (the largest kappa over the channels).
    """

    light: np.ndarray
    view: np.ndarray
    device: str = "free"
    kappa: list[float] = field(default_factory=list)
    report: PlanReport | None = None
    unit: str = ""
    condition: str = ""

    def __post_init__(self) -> None:
        if self.device == "dome" and not self.unit:
            self.unit = "view"  # plans stored before the light unit existed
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
        """Shots: distinct lights (views with ``unit="view"``) on a dome, else samples."""
        if self.device != "dome":
            return self.n_samples
        return int(np.unique(self.light if self.unit == "light" else self.view).size)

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
        if self.unit:
            out["plan_unit"] = self.unit
        if self.condition:
            out["plan_condition"] = self.condition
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
                final_kappa=(
                    (max(kappa) if a.get("plan_condition") == "max" else kappa[0])
                    if kappa
                    else float("nan")
                ),
                converged=bool(int(a.get("plan_converged", 0))),
            )
        return cls(
            sample_row // n_view,
            sample_row % n_view,
            str(a.get("plan_device", "free")),
            kappa,
            report,
            unit=str(a.get("plan_unit", "")),
            condition=str(a.get("plan_condition", "")),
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
    U: np.ndarray | Sequence[np.ndarray],
    n_samples: int,
    *,
    n_light: int,
    n_view: int,
    patch_size: int = 1,
    device: str = "free",
    unit: str = "light",
    lights: Sequence[int] | None = None,
    views: Sequence[int] | None = None,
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
        ``(light, view, py, px)``; or a sequence of such bases (one per
        channel, any k each): the plan then minimises the largest kappa over
        them (the joint system, :class:`~.kappa_tracking.JointKappa`).
    n_samples
        Direction pairs to measure (``dome``: rounded up to whole units).
    n_light, n_view
        Directions of the sampling.
    patch_size
        p of an ABTF basis (1: ABRDFs).
    device
        ``"free"`` (any pair) or ``"dome"`` (whole acquisition units).
    unit
        ``dome``: ``"light"`` (one flash recorded by the cameras ``views``; the
        parallel dome of den Brok et al.) or ``"view"`` (one camera recording
        the flashes ``lights``).
    lights
        Light indices recorded with each view (``unit="view"``; default all).
    views
        View indices recording each light (``unit="light"``; default all).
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
    joint = not isinstance(U, np.ndarray)
    bases = [np.asarray(u, np.float64) for u in (U if joint else [U])]
    k = max(u.shape[1] for u in bases)
    As = [row_groups(u, patch_size) for u in bases]  # (n_dir, p^2, k_c) each
    n_dir = n_light * n_view
    if any(A.shape[0] != n_dir for A in As):
        raise ParameterError(
            f"basis has {As[0].shape[0]} direction pairs, expected {n_light} x {n_view}"
        )
    if init is not None and device != "free":
        raise ParameterError("a start plan (init) is only supported for the free device")
    units, n_units, what = acquisition_units(
        device, unit, n_light, n_view, n_samples if init is None else init.n_samples, lights, views
    )
    per_unit = units.shape[1]
    check_sample_count(n_units * per_unit, k, patch_size)
    if n_units > units.shape[0]:
        raise ParameterError(f"{n_units} {what} requested but only {units.shape[0]} exist")

    def unit_rows(u: int) -> Any:
        rows = [A[units[u]].reshape(-1, A.shape[2]) for A in As]
        return rows if joint else rows[0]

    def gram(chosen: np.ndarray, A: np.ndarray) -> np.ndarray:
        R = A[units[chosen].ravel()].reshape(-1, A.shape[2])
        return R.T @ R

    def exact_kappa(dirs: np.ndarray) -> float:
        return max(kappa_exact(measured_rows(u, dirs, patch_size)) for u in bases)

    if init is None:
        chosen = rng.choice(units.shape[0], size=n_units, replace=False)
    else:
        chosen = np.unique(init.direction_index(n_view))
        if chosen.size != n_units:
            raise ParameterError("the start plan measures some (light, view) pair twice")
    in_plan = np.zeros(units.shape[0], bool)
    in_plan[chosen] = True

    def new_tracker():
        r = per_unit * As[0].shape[1]
        made = [
            make_tracker(gram(chosen, A), kappa_method, rows_per_swap=r, dense_max=dense_max)
            for A in As
        ]
        return JointKappa(made) if joint else made[0]

    tracker = new_tracker()
    score = tracker.score
    report = PlanReport(initial_kappa=exact_kappa(units[chosen].ravel()))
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
    report.final_kappa = exact_kappa(dirs)
    report.seconds = time.perf_counter() - t0
    return Plan(
        dirs // n_view,
        dirs % n_view,
        device,
        [report.final_kappa],
        report,
        unit=unit if device == "dome" else "",
        condition="max" if joint else "",
    )


def acquisition_units(
    device: str,
    unit: str,
    n_light: int,
    n_view: int,
    n_samples: int,
    lights: Sequence[int] | None = None,
    views: Sequence[int] | None = None,
) -> tuple[np.ndarray, int, str]:
    """The units a device acquires at once, as direction-pair indices ``light * n_view + view``.

    Returns
    -------
    units
        (n_units, pairs per unit) int64: ``free``: every pair alone; ``dome``
        with ``unit="light"``: row ``l`` holds light ``l`` with each of
        ``views``; with ``unit="view"``: row ``v`` holds view ``v`` with each
        of ``lights``.
    n_units
        Units needed for ``n_samples`` pairs (rounded up to whole units).
    what
        Their name (``"samples"``, ``"lights"`` or ``"views"``), for messages.

    Examples
    --------
    >>> units, n, what = acquisition_units("dome", "light", 3, 4, 5)
    >>> units[1].tolist(), n, what
    ([4, 5, 6, 7], 2, 'lights')
    """
    if device == "free":
        return np.arange(n_light * n_view)[:, None], int(n_samples), "samples"
    if device != "dome":
        raise ParameterError(f"unknown device {device!r}; use 'free', 'dome' (or pmap7_plan)")
    if unit == "light":
        if lights is not None:
            raise ParameterError("lights= selects the flashes of a view (unit='view'); use views=")
        vi = np.arange(n_view) if views is None else np.asarray(views, np.int64)
        units = np.arange(n_light)[:, None] * n_view + vi[None, :]  # light l -> its views
        return units, -(-int(n_samples) // vi.size), "lights"
    if unit == "view":
        if views is not None:
            raise ParameterError(
                "views= selects the cameras of a flash (unit='light'); use lights="
            )
        li = np.arange(n_light) if lights is None else np.asarray(lights, np.int64)
        units = li[None, :] * n_view + np.arange(n_view)[:, None]  # view v -> its lights
        return units, -(-int(n_samples) // li.size), "views"
    raise ParameterError(f"unknown acquisition unit {unit!r}; use 'light' or 'view'")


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
    condition: str | int | None = None,
    rank: int | None = None,
    **options: Any,
) -> Plan:
    """Make a plan for a :class:`~.linear_models.LinearModel` and report kappa per channel.

    ``device="pmap7"`` builds the baseline (``n_samples`` ignored); ``"free"``
    and ``"dome"`` run :func:`optimise_plan` (``unit``, ``steps`` ... in
    ``options``).

    Parameters
    ----------
    condition
        What Algorithm 1 minimises: a channel (name such as ``"logY"`` or
        index) — kappa of that channel's ``M U``, as den Brok et al.'s
        Algorithm 1 tests ``kappa(M U)`` of one basis (their errors are all
        log Y) — or ``"max"``: the largest kappa over every channel (the
        joint system one plan measures). Default: ``channel`` (0 = log Y).

    Examples
    --------
    >>> from cgstore.btfstore.sparse.linear_models import LinearModel
    >>> from cgstore.btfstore.factorize.merge import EigenModel
    >>> rng = np.random.default_rng(0)
    >>> bases = [EigenModel(np.linalg.qr(rng.standard_normal((36, 5)))[0], np.ones(5), 1, 1.0)
    ...          for _ in range(2)]
    >>> d = np.linspace(0.1, 1.0, 6)
    >>> m = LinearModel("c", 1, ["a", "b"], bases, [], None, d, d, d, d)
    >>> plan = plan_for_model(m, 12, device="dome", condition="max", steps=100)
    >>> plan.unit, plan.shots, plan.condition, len(plan.kappa)
    ('light', 2, 'max', 2)
    """
    names = list(model.channels)
    if condition is None:
        condition = int(channel)
    if isinstance(condition, str) and condition != "max":
        if condition not in names:
            raise ParameterError(
                f"unknown --condition {condition!r}; use one of {', '.join(names)} or max"
            )
        condition = names.index(condition)
    if device.startswith("pmap"):
        grid = int(device[4:] or 7)
        plan = pmap_plan(
            model.light_theta, model.light_phi, model.view_theta, model.view_phi, grid=grid
        )
    else:
        if n_samples is None:
            raise ParameterError("an optimised plan needs a sample count (--samples)")
        U = (
            [model.basis(c, rank) for c in range(len(names))]
            if condition == "max"
            else model.basis(int(condition), rank)
        )
        plan = optimise_plan(
            U,
            int(n_samples),
            n_light=model.n_light,
            n_view=model.n_view,
            patch_size=model.patch_size,
            device=device,
            **options,
        )
        plan.condition = "max" if condition == "max" else names[int(condition)]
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
