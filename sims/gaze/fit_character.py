"""Fit the character parameters of the closed-form model (Eq. 8-10) to a whole trial.

Where :mod:`sims.gaze.fit` fits free Gaussians per cycle, this fits the
paper's model itself: every cycle's peak follows from its obstacle geometry
(``theta_G``, distance ``l``) through Eq. 8, so one small set of character
parameters -- ``alpha``, ``sigma_H``, ``sigma_E``, ``t_E``, ``beta``,
``theta_B`` and two baselines -- describes all cycles at once. Bounded
least squares (:func:`scipy.optimize.least_squares`) over head and eye
together; ``theta_Vmax`` is the scene's (20 deg walking, 30 deg running).

``theta_B`` and ``beta`` enter Eq. 8 only as ``theta_B - l / beta``: with
distances that vary little over a trial they trade off against each other,
and only that combination is well determined (the tests check it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from cgstore.formats.errors import NumericalError
from scipy.optimize import least_squares

from .model import Character, Cycles, cycle_curves, peak_amplitudes

NAMES = ("alpha", "sigma_h_s", "sigma_e_s", "t_e_s", "beta_m_per_rad", "theta_b_rad")


@dataclass
class CharacterFit:
    """Fitted character, baselines and residuals (degrees)."""

    character: Character
    head_offset: float
    eye_offset: float
    rmse_head_deg: float
    rmse_eye_deg: float
    success: bool


def model_curves(
    t: np.ndarray,
    cycles: Cycles,
    theta_g: np.ndarray,
    distance_m: np.ndarray,
    character: Character,
    theta_vmax_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Head and eye pitch of all cycles (NaN geometry: cycle not attended, zero)."""
    head = np.zeros_like(np.asarray(t, float))
    eye = np.zeros_like(head)
    for t0, t1, g, l in zip(cycles.start, cycles.end, theta_g, distance_m, strict=True):
        if not (np.isfinite(g) and np.isfinite(l)):
            continue
        a, _ = peak_amplitudes(g, l, character, theta_vmax_rad)
        hc, ec = cycle_curves(t, t0, t1 - t0, [float(a)], character)
        head += hc
        eye += ec
    return head, eye


def fit_character(
    t_head: np.ndarray,
    head: np.ndarray,
    cycles: Cycles,
    theta_g: np.ndarray,
    distance_m: np.ndarray,
    *,
    t_eye: np.ndarray | None = None,
    eye: np.ndarray | None = None,
    theta_vmax_rad: float = 20 * math.pi / 180,
    initial: Character | None = None,
) -> CharacterFit:
    """Fit the character parameters to a trial with known obstacle geometry per cycle.

    Without an eye signal ``alpha`` is still identified (it sets how much of
    Eq. 8's angle the head takes), but ``sigma_E`` and ``t_E`` are not, and
    stay at their initial values.
    """
    init = initial or Character()
    th = np.asarray(t_head, float)
    h = np.asarray(head, float)
    okh = np.isfinite(h)
    with_eye = t_eye is not None and eye is not None
    if with_eye:
        te = np.asarray(t_eye, float)
        e = np.asarray(eye, float)
        oke = np.isfinite(e)
    x0 = [getattr(init, n) for n in NAMES] + [0.0, 0.0]
    lo = [0.1, 0.01, 0.01, -0.2, 1.0, -math.pi / 4, -math.pi, -math.pi]
    hi = [10.0, 0.5, 0.5, 0.2, 500.0, math.pi / 4, math.pi, math.pi]
    x0 = np.clip(np.asarray(x0, float), np.asarray(lo) + 1e-9, np.asarray(hi) - 1e-9)

    def unpack(x: np.ndarray) -> tuple[Character, float, float]:
        ch = Character(**dict(zip(NAMES, map(float, x[:6]), strict=True)), eye_height_m=1.0)
        return ch, float(x[6]), float(x[7])

    def residual(x: np.ndarray) -> np.ndarray:
        ch, ch_off, ce_off = unpack(x)
        mh, _ = model_curves(th, cycles, theta_g, distance_m, ch, theta_vmax_rad)
        r = (mh[okh] + ch_off - h[okh]) / math.sqrt(okh.sum())
        if with_eye:
            _, me = model_curves(te, cycles, theta_g, distance_m, ch, theta_vmax_rad)
            r = np.concatenate([r, (me[oke] + ce_off - e[oke]) / math.sqrt(oke.sum())])
        return r

    sol = least_squares(residual, x0, bounds=(lo, hi), method="trf", x_scale="jac")
    if not np.all(np.isfinite(sol.x)):
        raise NumericalError(f"character fit diverged ({sol.message})")
    ch, ch_off, ce_off = unpack(sol.x)
    mh, _ = model_curves(th, cycles, theta_g, distance_m, ch, theta_vmax_rad)
    rh = math.degrees(float(np.sqrt(np.mean((mh[okh] + ch_off - h[okh]) ** 2))))
    re = float("nan")
    if with_eye:
        _, me = model_curves(te, cycles, theta_g, distance_m, ch, theta_vmax_rad)
        re = math.degrees(float(np.sqrt(np.mean((me[oke] + ce_off - e[oke]) ** 2))))
    return CharacterFit(ch, ch_off, ce_off, rh, re, bool(sol.success))
