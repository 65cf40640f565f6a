"""Fit the model to measured head and eye pitch, cycle by cycle (bounded least squares).

Per cycle (``n_peaks`` steps: 1 for a step, 2 for a stride) the measured
curves are modelled as (Eq. 1, 2, 6 plus a baseline)::

    head(t) = c_H + sum_k A_k exp(-(t - t0 - mu - k T/n)^2 / (2 sigma_H^2))
    eye(t)  = c_E + sum_k (A_k / alpha) exp(-(t - t0 - mu - k T/n - t_E)^2 / (2 sigma_E^2))

``A_k`` is the cycle's ``theta_Hmax`` (one per step), ``mu`` the peak time
after the cycle start (the paper fixes ``T_F / 2``; fitted here within the
first step), ``c_H``/``c_E`` baselines (marker-based head pitch carries an
anatomical offset; an eye tracker its calibration offset). Without an eye
signal only the head parameters are fitted and the eye ones are NaN.
:func:`scipy.optimize.least_squares` (``trf``, bounds below) minimises the
residuals in radians; RMSEs are reported in degrees.

Two weak priors keep ill-determined cycles sane: residuals
``w log(alpha)`` and ``w t_E / T`` with ``w`` = :data:`PRIOR_WEIGHT` (a few
thousandths of a radian: negligible where the data determine the
parameters). A cycle whose eye signal misses the head peak (a blink) is
fitted on the head alone.

When the obstacle geometry of a cycle is known (``theta_G``, distance
``l``), the view angle implied by the fit follows from Eq. 8,
``theta_V = theta_G - theta_B - A (1 + 1/alpha)``, and ``beta = l /
(theta_Vmax - theta_V)``; both are reported as extra parameters.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from cgstore.formats.errors import NumericalError
from scipy.optimize import least_squares

from .model import Cycles

if TYPE_CHECKING:
    import xarray as xr

DEG = math.pi / 180.0
MIN_SAMPLES = 6
#: Weight of the weak priors log(alpha) ~ 0 and t_E ~ 0 (radian-equivalent residuals).
PRIOR_WEIGHT = 0.002


def parameter_names(n_peaks: int, with_eye: bool = True) -> list[str]:
    """Names of the fitted parameters, in storage order."""
    amps = ["theta_hmax"] + [f"theta_hmax_{k + 1}" for k in range(1, n_peaks)]
    names = amps + ["mu", "sigma_h", "head_offset"]
    if with_eye:
        names += ["alpha", "t_e", "sigma_e", "eye_offset"]
    return names


PARAMETER_UNITS = {
    "mu": "s",
    "sigma_h": "s",
    "t_e": "s",
    "sigma_e": "s",
    "alpha": "1",
    "beta": "m rad-1",
    "distance": "m",
    "head_offset": "rad",
    "eye_offset": "rad",
}


@dataclass
class CycleFit:
    """The fit of one cycle."""

    params: dict[str, float]
    rmse_head_deg: float
    rmse_eye_deg: float
    n_head: int
    n_eye: int
    success: bool
    message: str


@dataclass
class FitResult:
    """Fits of every cycle of a trial."""

    cycles: Cycles
    names: list[str]
    fits: list[CycleFit]

    def table(self) -> np.ndarray:
        """``(cycle, parameter)`` array of fitted values (NaN where not fitted)."""
        return np.array([[f.params.get(n, np.nan) for n in self.names] for f in self.fits])

    @property
    def rmse_head_deg(self) -> np.ndarray:
        return np.array([f.rmse_head_deg for f in self.fits])

    @property
    def rmse_eye_deg(self) -> np.ndarray:
        return np.array([f.rmse_eye_deg for f in self.fits])


def cycle_model(
    p: dict[str, float], t: np.ndarray, t0: float, duration: float, n_peaks: int, signal: str
) -> np.ndarray:
    """Evaluate the fitted per-cycle model (``signal`` ``"head"`` or ``"eye"``) at ``t``."""
    step = duration / n_peaks
    amps = [p["theta_hmax"]] + [p[f"theta_hmax_{k + 1}"] for k in range(1, n_peaks)]
    out = np.zeros_like(np.asarray(t, float))
    for k, a in enumerate(amps):
        centre = t0 + p["mu"] + k * step
        if signal == "head":
            out = out + a * np.exp(-((t - centre) ** 2) / (2 * p["sigma_h"] ** 2))
        else:
            centre = centre + p["t_e"]
            out = out + (a / p["alpha"]) * np.exp(-((t - centre) ** 2) / (2 * p["sigma_e"] ** 2))
    return out + p["head_offset" if signal == "head" else "eye_offset"]


def _initial(
    th: np.ndarray, h: np.ndarray, t0: float, T: float, n: int
) -> tuple[list[float], float]:
    step = T / n
    base = float(np.percentile(h, 10))
    amps = []
    for k in range(n):
        sel = (th >= t0 + k * step) & (th < t0 + (k + 1) * step)
        amps.append(float(np.max(h[sel]) - base) if sel.any() else float(np.max(h) - base))
    return amps, base


def _jacobian(
    x: np.ndarray,
    th: np.ndarray,
    te: np.ndarray | None,
    t0: float,
    step: float,
    n: int,
    hscale: float,
    escale: float,
) -> np.ndarray:
    """Analytic Jacobian of the stacked (head, eye) residuals w.r.t. the parameter vector."""
    amps, mu, sh, _ = x[:n], x[n], x[n + 1], x[n + 2]
    n_par = x.size
    rows = th.size + (te.size if te is not None else 0)
    J = np.zeros((rows, n_par))
    for k in range(n):
        d = th - (t0 + mu + k * step)
        g = np.exp(-(d**2) / (2 * sh * sh))
        J[: th.size, k] = g
        J[: th.size, n] += amps[k] * g * d / (sh * sh)
        J[: th.size, n + 1] += amps[k] * g * d * d / (sh**3)
    J[: th.size, n + 2] = 1.0
    J[: th.size] *= hscale
    if te is not None:
        alpha, t_e, se = x[n + 3], x[n + 4], x[n + 5]
        E = J[th.size :]
        for k in range(n):
            d = te - (t0 + mu + k * step + t_e)
            g = np.exp(-(d**2) / (2 * se * se))
            a = amps[k] / alpha
            E[:, k] = g / alpha
            E[:, n] += a * g * d / (se * se)
            E[:, n + 3] += -amps[k] * g / (alpha * alpha)
            E[:, n + 4] += a * g * d / (se * se)
            E[:, n + 5] += a * g * d * d / (se**3)
        E[:, n + 6] = 1.0
        E *= escale
    return J


def _solve(
    names: list[str],
    x0: list[float],
    lo: list[float],
    hi: list[float],
    data: tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None],
    t0: float,
    T: float,
    n_peaks: int,
    prior: float,
) -> tuple[dict[str, float], Any]:
    th, h, te, e = data
    step = T / n_peaks
    with_eye = te is not None
    hscale = 1.0 / math.sqrt(th.size)
    escale = 1.0 / math.sqrt(te.size) if with_eye else 0.0
    ia, it = n_peaks + 3, n_peaks + 4  # alpha, t_e

    def unpack(x: np.ndarray) -> dict[str, float]:
        return dict(zip(names, map(float, x), strict=True))

    def residual(x: np.ndarray) -> np.ndarray:
        p = unpack(x)
        r = (cycle_model(p, th, t0, T, n_peaks, "head") - h) * hscale
        if with_eye:
            r_e = (cycle_model(p, te, t0, T, n_peaks, "eye") - e) * escale
            r_p = [prior * math.log(x[ia]), prior * x[it] / step]
            r = np.concatenate([r, r_e, r_p])
        return r

    def jacobian(x: np.ndarray) -> np.ndarray:
        J = _jacobian(x, th, te, t0, step, n_peaks, hscale, escale)
        if with_eye:
            P = np.zeros((2, x.size))
            P[0, ia] = prior / x[ia]
            P[1, it] = prior / step
            J = np.vstack([J, P])
        return J

    x0a = np.clip(np.asarray(x0, float), np.asarray(lo) + 1e-12, np.asarray(hi) - 1e-12)
    sol = least_squares(residual, x0a, jac=jacobian, bounds=(lo, hi), method="trf", x_scale="jac")
    if not np.all(np.isfinite(sol.x)):
        raise NumericalError(f"cycle [{t0:.3f}, {t0 + T:.3f}] s: the fit diverged ({sol.message})")
    return unpack(sol.x), sol


def _eye_covers_peaks(
    te: np.ndarray, p: dict[str, float], t0: float, step: float, n_peaks: int, t_eye: np.ndarray
) -> bool:
    """Whether the eye signal has at least half its samples around every head peak."""
    dt = float(np.median(np.diff(t_eye))) if t_eye.size > 1 else 0.0
    if not dt > 0:
        return False
    half = max(1.5 * p["sigma_h"], 2 * dt)
    for k in range(n_peaks):
        c = t0 + p["mu"] + k * step
        n_in = int(np.count_nonzero((te >= c - half) & (te <= c + half)))
        if n_in < 0.5 * (2 * half / dt):
            return False
    return True


def fit_cycle(
    t_head: np.ndarray,
    head: np.ndarray,
    t0: float,
    t1: float,
    *,
    n_peaks: int = 1,
    t_eye: np.ndarray | None = None,
    eye: np.ndarray | None = None,
    fix_mu: bool = False,
    prior_weight: float = PRIOR_WEIGHT,
) -> CycleFit:
    """Fit one cycle ``[t0, t1]``; NaN samples are ignored (see the module docstring).

    Two stages: the head alone (Eq. 1 + baseline), then head and eye together
    from that start (Eq. 1, 2, 6). The eye is left out of a cycle (its
    parameters NaN, ``message`` says why) when it has too few samples or
    misses the head peaks (a blink): its amplitude ``theta_Hmax / alpha``
    would then be unconstrained.
    """
    T = t1 - t0
    if not T > 0:
        raise NumericalError(f"cycle [{t0}, {t1}] has no duration")
    step = T / n_peaks
    sh = (t_head >= t0) & (t_head <= t1) & np.isfinite(head)
    th, h = t_head[sh], head[sh]
    nan = {n: np.nan for n in parameter_names(n_peaks)}
    if th.size < MIN_SAMPLES:
        return CycleFit(nan, np.nan, np.nan, int(th.size), 0, False, "too few head samples")
    amps, base = _initial(th, h, t0, T, n_peaks)
    x0 = amps + [step / 2, step / 4, base]
    lo = [-math.pi / 2] * n_peaks + [0.0, 0.05 * step, -math.pi]
    hi = [math.pi / 2] * n_peaks + [step, step, math.pi]
    if fix_mu:
        lo[n_peaks] = step / 2 - 1e-9
        hi[n_peaks] = step / 2 + 1e-9
    head_names = parameter_names(n_peaks, False)
    p, sol = _solve(head_names, x0, lo, hi, (th, h, None, None), t0, T, n_peaks, prior_weight)
    message = str(sol.message)
    te = e = None
    if t_eye is not None and eye is not None:
        t_eye = np.asarray(t_eye, float)
        eye = np.asarray(eye, float)
        se = (t_eye >= t0) & (t_eye <= t1) & np.isfinite(eye)
        te, e = t_eye[se], eye[se]
        if te.size < MIN_SAMPLES:
            te = e = None
            message = "eye left out: too few eye samples"
        elif not _eye_covers_peaks(te, p, t0, step, n_peaks, t_eye):
            te = e = None
            message = "eye left out: no eye samples around the head peak (blink or track loss)"
    if te is not None:
        e_amps, e_base = _initial(te, e, t0, T, n_peaks)
        ratio = p["theta_hmax"] / e_amps[0] if abs(e_amps[0]) > 1e-6 else 1.0
        x1 = [p[n] for n in head_names] + [
            float(np.clip(abs(ratio), 0.2, 5.0)),
            0.0,
            p["sigma_h"],
            e_base,
        ]
        lo_e = lo + [0.1, -step / 2, 0.05 * step, -math.pi]
        hi_e = hi + [10.0, step / 2, step, math.pi]
        names = parameter_names(n_peaks, True)
        p, sol = _solve(names, x1, lo_e, hi_e, (th, h, te, e), t0, T, n_peaks, prior_weight)
        message = str(sol.message)
    rh = math.degrees(
        float(np.sqrt(np.mean((cycle_model(p, th, t0, T, n_peaks, "head") - h) ** 2)))
    )
    re = np.nan
    if te is not None:
        re = math.degrees(
            float(np.sqrt(np.mean((cycle_model(p, te, t0, T, n_peaks, "eye") - e) ** 2)))
        )
    full = {n: p.get(n, np.nan) for n in parameter_names(n_peaks)}
    return CycleFit(
        full,
        rh,
        re,
        int(th.size),
        int(te.size) if te is not None else 0,
        bool(sol.success),
        message,
    )


def fit_trial(
    t_head: np.ndarray,
    head: np.ndarray,
    cycles: Cycles,
    *,
    t_eye: np.ndarray | None = None,
    eye: np.ndarray | None = None,
    fix_mu: bool = False,
    geometry: dict[str, np.ndarray] | None = None,
    theta_vmax_rad: float = 20 * DEG,
    theta_b_rad: float = 0.0,
) -> FitResult:
    """Fit every cycle; optionally derive ``theta_V`` and ``beta`` from known geometry.

    Parameters
    ----------
    t_head, head
        Head pitch and its clock (s, rad).
    cycles
        The cycles (:func:`sims.gaze.gait.trial_cycles`).
    t_eye, eye
        Eye pitch and its own clock (no resampling needed), optional.
    geometry
        ``{"theta_g": (cycle,), "distance": (cycle,)}`` of the attended obstacle.

    Examples
    --------
    >>> import numpy as np
    >>> from cgstore.sims.gaze.model import Cycles
    >>> t = np.linspace(0, 0.5, 61)
    >>> h = 0.2 * np.exp(-((t - 0.25) ** 2) / (2 * 0.06**2))
    >>> r = fit_trial(t, h, Cycles(np.array([0.0]), np.array([0.5])))
    >>> round(r.fits[0].params["theta_hmax"], 3), r.fits[0].rmse_head_deg < 1e-3
    (0.2, True)
    """
    t_head = np.asarray(t_head, float)
    head = np.asarray(head, float)
    fits = []
    for t0, t1 in zip(cycles.start, cycles.end, strict=True):
        fits.append(
            fit_cycle(
                t_head,
                head,
                float(t0),
                float(t1),
                n_peaks=cycles.n_peaks,
                t_eye=t_eye,
                eye=eye,
                fix_mu=fix_mu,
            )
        )
    names = parameter_names(cycles.n_peaks)
    if geometry is not None:
        names = names + ["theta_g", "distance", "theta_v", "beta"]
        for k, f in enumerate(fits):
            g = float(geometry["theta_g"][k])
            dist = float(geometry["distance"][k])
            alpha = f.params.get("alpha", np.nan)
            tv = g - theta_b_rad - f.params["theta_hmax"] * (1 + 1 / alpha)
            denom = theta_vmax_rad - tv
            f.params.update(
                theta_g=g,
                distance=dist,
                theta_v=tv,
                beta=dist / denom if abs(denom) > 1e-12 else np.nan,
            )
    return FitResult(cycles, names, fits)


def model_curve(result: FitResult, t: np.ndarray, signal: str = "head") -> np.ndarray:
    """The fitted model on clock ``t`` (NaN outside the cycles and for unfitted cycles)."""
    out = np.full(np.shape(t), np.nan)
    c = result.cycles
    for t0, t1, f in zip(c.start, c.end, result.fits, strict=True):
        if not np.isfinite(f.params.get("theta_hmax", np.nan)):
            continue
        if signal == "eye" and not np.isfinite(f.params.get("alpha", np.nan)):
            continue
        sel = (t >= t0) & (t <= t1)
        out[sel] = cycle_model(f.params, np.asarray(t)[sel], t0, t1 - t0, c.n_peaks, signal)
    return out


def to_dataset(
    ds: Any,
    result: FitResult,
    *,
    head: np.ndarray | None = None,
    head_dim: str = "time_mocap",
    **attrs: Any,
) -> xr.Dataset:
    """The trial with the fit stored beside its streams (a new, validated ``gaze`` dataset).

    Adds ``cycle_start``/``cycle_end``/``cycle_foot`` (cycle), ``parameter``
    names, ``fit_parameter`` (cycle, parameter) in SI units (angles rad,
    times s), ``fit_rmse_head``/``fit_rmse_eye`` (cycle) in **degrees**
    (the report value), ``model_head_pitch`` (time_mocap) and
    ``model_eye_pitch`` (time_eye), and the measured head pitch when given
    (``head_pitch`` on ``time_mocap``, else ``head_pitch_<stream>`` on
    ``head_dim``, e.g. ``head_pitch_imu``). Earlier fit variables are replaced.
    """
    from cgstore.formats.readers._gaze_common import annotate_clocks, funnel_variables
    from cgstore.formats.schemas import gaze

    drop = [
        v
        for v in ds.variables
        if str(v).startswith(("cycle_", "fit_", "model_")) or str(v) == "parameter"
    ]
    ds = ds.drop_vars(drop)
    head_var = "head_pitch" if head_dim == "time_mocap" else f"head_pitch_{head_dim[5:]}"
    if head is not None:
        ds = ds.drop_vars([v for v in (head_var,) if v in ds])
    clocks = {str(d)[5:]: dict(ds[d].attrs) for d in ds.dims if str(d).startswith("time_")}
    streams, variables = funnel_variables(ds)
    c = result.cycles
    variables.update(
        cycle_start=np.asarray(c.start, float),
        cycle_end=np.asarray(c.end, float),
        cycle_foot=(("cycle",), np.asarray(c.foot or [""] * c.start.size, str), {}),
        parameter=(("parameter",), np.asarray(result.names, str), {}),
        fit_parameter=(
            ("cycle", "parameter"),
            result.table(),
            {
                "long_name": "fitted model parameters (angles rad, times s)",
                "parameter_units": json.dumps(
                    {n: PARAMETER_UNITS.get(n, "rad") for n in result.names}
                ),
            },
        ),
        fit_rmse_head=(("cycle",), result.rmse_head_deg, {"units": "degree"}),
        fit_rmse_eye=(("cycle",), result.rmse_eye_deg, {"units": "degree"}),
    )
    if head is not None:
        if head_var == "head_pitch":
            variables["head_pitch"] = np.asarray(head)
        else:
            variables[head_var] = ((head_dim,), np.asarray(head, float), {"units": "rad"})
    variables["model_head_pitch"] = (
        (head_dim,),
        model_curve(result, ds[head_dim].values, "head"),
        {"units": "rad"},
    )
    if "time_eye" in ds.dims:
        variables["model_eye_pitch"] = (
            ("time_eye",),
            model_curve(result, ds["time_eye"].values, "eye"),
            {"units": "rad"},
        )
    merged = dict(ds.attrs)
    for k in ("cgstore_kind", "cgstore_version"):
        merged.pop(k, None)
    rh = result.rmse_head_deg
    merged.update(
        fit_cycle_kind=c.kind,
        fit_head_variable=head_var,
        fit_head_clock=head_dim,
        fit_rmse_head_deg_mean=float(np.nanmean(rh)) if np.any(np.isfinite(rh)) else float("nan"),
        **attrs,
    )
    out = gaze.from_numpy(streams, variables, **merged)
    return annotate_clocks(
        out, {k: {a: v for a, v in d.items() if a != "units"} for k, d in clocks.items()}
    )
