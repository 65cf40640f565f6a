"""The visuomotor coordination model of Iwao et al. (Eq. 1-10): head and eye pitch per gait cycle.

Per cycle of duration ``T_F`` (a step, or a stride holding ``n_peaks`` steps)
the head and eye pitch are Gaussians (Eq. 1-2)::

    theta_H(t) = theta_Hmax exp(-(t - mu)^2 / (2 sigma_H^2))
    theta_E(t) = theta_Emax exp(-(t - (mu + t_E))^2 / (2 sigma_E^2))

with ``mu = T_F / 2`` from the cycle start. The obstacle direction is shared
between body, head, eye and the view angle (Eq. 3, 5)::

    theta_G = theta_H + theta_E + theta_B + (theta_Vmax - l / beta)

with ``theta_Hmax = alpha theta_Emax`` (Eq. 6). Evaluated at ``t = mu`` with
``t_E ~ 0`` this gives the closed form (Eq. 8-10)::

    theta_Hmax = (theta_G - theta_B - (theta_Vmax - l / beta)) / (1 + 1 / alpha)
    theta_Emax = (theta_G - theta_B - (theta_Vmax - l / beta)) / (1 + alpha)

(The paper's Eq. 7 writes ``alpha theta_Hmax`` for the eye term, which
contradicts Eq. 6, 8 and 10; Eq. 6/8/10 are implemented.) For walking and
running ``theta_G = arctan(h / l)`` with ``h`` the eye height above the
obstacle and ``l`` the horizontal distance to it at mid-cycle; on stairs the
obstacle of each cycle is the edge of the next step. Scenes differ by
``theta_Vmax`` (20 deg walking, 30 deg running) and by cadence and speed.

Conventions: angles in radians, pitch positive looking *down*; times in
seconds; lengths in metres; ``beta`` in metres per radian (so ``l / beta``
is an angle).

Several obstacles (the paper's limitation section)
--------------------------------------------------
Only obstacles *ahead* (``l > 0``) and within ``attention_range_m`` count;
a cycle with none gets zero amplitude (the subjects stopped attending to
the obstacle once they had passed it). With several candidates:

``"nearest"``
    the one with the smallest horizontal distance ``l``.
``"saliency"``
    a saliency-weighted choice: weights ``w_i = s_i exp(-l_i / d0)`` over the
    candidates (``s_i`` the obstacle's saliency, default 1; ``d0`` =
    ``saliency_distance_m``), normalised; the cycle uses
    ``theta_G = sum w_i theta_G,i`` and ``l = sum w_i l_i``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from cgstore.formats.errors import NumericalError

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Character:
    """Character parameters (Sect. 4.2.4).

    Parameters
    ----------
    alpha
        Head/eye amplitude ratio ``theta_Hmax / theta_Emax`` (carefulness), > 0.
    sigma_h_s, sigma_e_s
        Widths of the head and eye Gaussians, seconds (individuality).
    t_e_s
        Eye lag behind the head peak, seconds.
    eye_height_m
        Eye height above the ground the character stands on, metres.
    theta_b_rad
        Body pitch (positive leaning forward), radians; constant.
    beta_m_per_rad
        View-angle distance scale: ``theta_V = theta_Vmax - l / beta``.
    """

    alpha: float = 1.5
    sigma_h_s: float = 0.08
    sigma_e_s: float = 0.06
    t_e_s: float = 0.03
    eye_height_m: float = 1.6
    theta_b_rad: float = 0.0
    beta_m_per_rad: float = 20.0

    def __post_init__(self) -> None:
        for name in ("alpha", "sigma_h_s", "sigma_e_s", "eye_height_m", "beta_m_per_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise NumericalError(f"Character.{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class Scene:
    """A kind of locomotion: view angle, cadence, speed, terrain.

    Parameters
    ----------
    name
        ``walking``, ``running`` or ``stairs``.
    theta_vmax_rad
        Downward view angle (20 deg walking, 30 deg running).
    step_time_s
        Duration of one step (the paper's cycle ``T_F``).
    speed_m_s
        Forward speed along the path.
    stair_rise_m, stair_tread_m, stair_start_m, stair_steps
        Staircase (``stairs`` only): step height, depth, where the first
        step begins along the path, and the number of steps.
    """

    name: str
    theta_vmax_rad: float
    step_time_s: float
    speed_m_s: float
    stair_rise_m: float = 0.0
    stair_tread_m: float = 0.0
    stair_start_m: float = 0.0
    stair_steps: int = 0


SCENES: dict[str, Scene] = {
    "walking": Scene("walking", 20 * DEG, step_time_s=0.55, speed_m_s=1.3),
    "running": Scene("running", 30 * DEG, step_time_s=0.35, speed_m_s=3.5),
    "stairs": Scene(
        "stairs",
        20 * DEG,
        step_time_s=0.6,
        speed_m_s=0.47,
        stair_rise_m=0.17,
        stair_tread_m=0.28,
        stair_start_m=1.0,
        stair_steps=8,
    ),
}


@dataclass(frozen=True)
class Obstacle:
    """An obstacle on (or beside) the path: ``position`` (along, lateral, height) in metres."""

    position: tuple[float, float, float]
    saliency: float = 1.0


@dataclass(frozen=True)
class Attention:
    """How a cycle picks its obstacle (see the module docstring)."""

    choice: str = "nearest"
    attention_range_m: float = 12.0
    saliency_distance_m: float = 3.0

    def __post_init__(self) -> None:
        if self.choice not in ("nearest", "saliency"):
            raise NumericalError(f"attention choice {self.choice!r}: expected nearest or saliency")


@dataclass
class Cycles:
    """Gait cycles: ``start``, ``end`` (s); each holds ``n_peaks`` steps (1 step, 2 stride)."""

    start: np.ndarray
    end: np.ndarray
    n_peaks: int = 1
    kind: str = "step"
    foot: list[str] = field(default_factory=list)

    @property
    def duration(self) -> np.ndarray:
        return self.end - self.start


# --------------------------------------------------------------------------- Eq. 1-10


def gaussian(t: np.ndarray, amplitude: float, centre: float, sigma: float) -> np.ndarray:
    """``amplitude exp(-(t - centre)^2 / (2 sigma^2))`` (Eq. 1-2)."""
    if not sigma > 0:
        raise NumericalError(f"Gaussian width must be positive, got {sigma!r}")
    return amplitude * np.exp(-((np.asarray(t) - centre) ** 2) / (2.0 * sigma * sigma))


def view_angle(distance_m: np.ndarray | float, theta_vmax_rad: float, beta: float) -> np.ndarray:
    """``theta_V = theta_Vmax - l / beta`` (Eq. 5), radians."""
    return theta_vmax_rad - np.asarray(distance_m, dtype=np.float64) / beta


def obstacle_angle(eye_height_m: np.ndarray | float, distance_m: np.ndarray | float) -> np.ndarray:
    """``theta_G = arctan(h / l)`` (Sect. 4.2.1), radians, positive below the horizon."""
    return np.arctan2(np.asarray(eye_height_m, float), np.asarray(distance_m, float))


def peak_amplitudes(
    theta_g: np.ndarray | float,
    distance_m: np.ndarray | float,
    character: Character,
    theta_vmax_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form peaks (Eq. 8-10): ``theta_Hmax`` and ``theta_Emax = theta_Hmax / alpha``.

    Examples
    --------
    >>> import numpy as np
    >>> h, e = peak_amplitudes(np.radians(30), 2.0, Character(alpha=1.0), np.radians(20))
    >>> bool(np.isclose(h, e))
    True
    """
    rest = (
        np.asarray(theta_g, float)
        - character.theta_b_rad
        - view_angle(distance_m, theta_vmax_rad, character.beta_m_per_rad)
    )
    head = rest / (1.0 + 1.0 / character.alpha)
    eye = rest / (1.0 + character.alpha)
    return head, eye


def cycle_curves(
    t: np.ndarray,
    start: float,
    duration: float,
    head_peaks: Sequence[float],
    character: Character,
    *,
    mu_s: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Head and eye pitch of one cycle holding ``len(head_peaks)`` steps (Eq. 1, 2, 6).

    Peak ``k`` sits at ``start + mu + k duration / n`` with ``mu`` (default
    the paper's ``T_F / 2`` of one step) and the eye peak ``t_E`` later.
    """
    n = len(head_peaks)
    step = duration / n
    mu = step / 2.0 if mu_s is None else mu_s
    head = np.zeros_like(np.asarray(t, float))
    eye = np.zeros_like(head)
    for k, amp in enumerate(head_peaks):
        centre = start + mu + k * step
        head = head + gaussian(t, amp, centre, character.sigma_h_s)
        eye = eye + gaussian(
            t, amp / character.alpha, centre + character.t_e_s, character.sigma_e_s
        )
    return head, eye


# --------------------------------------------------------------------------- paths and scenes


def ground_height(scene: Scene, along_m: np.ndarray) -> np.ndarray:
    """Height of the ground under the character (stairs rise step by step), metres."""
    x = np.asarray(along_m, dtype=np.float64)
    if scene.stair_steps <= 0 or scene.stair_tread_m <= 0:
        return np.zeros_like(x)
    k = np.floor((x - scene.stair_start_m) / scene.stair_tread_m) + 1
    return np.clip(k, 0, scene.stair_steps) * scene.stair_rise_m


def path_points(waypoints: np.ndarray, arc_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(n, 2)`` and headings ``(n,)`` (rad, +x towards +y) at arc lengths on a polyline.

    Beyond the last waypoint the last segment is extended.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 2:
        raise NumericalError(f"a path needs at least two (x, y) waypoints, got shape {w.shape}")
    seg = np.diff(w, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    if np.any(length <= 0):
        raise NumericalError("a path's consecutive waypoints must differ")
    cum = np.concatenate([[0.0], np.cumsum(length)])
    s = np.asarray(arc_m, dtype=np.float64)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(length) - 1)
    frac = (s - cum[k]) / length[k]
    pts = w[k] + seg[k] * frac[..., None]
    heading = np.arctan2(seg[k, 1], seg[k, 0])
    return pts, heading


def stair_obstacles(scene: Scene, waypoints: np.ndarray | None = None) -> list[Obstacle]:
    """The front edge of every step as an obstacle (the next step is what a climber watches).

    Steps are laid along the path (arc length ``stair_start_m + k stair_tread_m``).
    """
    arcs = scene.stair_start_m + np.arange(scene.stair_steps) * scene.stair_tread_m
    if waypoints is None:
        pts = np.stack([arcs, np.zeros_like(arcs)], axis=1)
    else:
        pts, _ = path_points(waypoints, arcs)
    return [
        Obstacle((float(p[0]), float(p[1]), (k + 1) * scene.stair_rise_m))
        for k, p in enumerate(pts)
    ]


def attend(
    position: float | Sequence[float],
    eye_z_m: float,
    obstacles: Sequence[Obstacle],
    attention: Attention,
    *,
    heading_rad: float = 0.0,
) -> tuple[float, float] | None:
    """``(theta_G, l)`` of the obstacle a cycle attends to, or ``None`` when none is ahead.

    ``position`` is the character's ``(x, y)`` (or ``x`` on the x axis);
    an obstacle is ahead when it lies in front along ``heading_rad``; ``l``
    is the horizontal distance to it.
    """
    px, py = (float(position), 0.0) if np.ndim(position) == 0 else map(float, position)
    fx, fy = math.cos(heading_rad), math.sin(heading_rad)
    cands = []
    for ob in obstacles:
        dx, dy = ob.position[0] - px, ob.position[1] - py
        l = math.hypot(dx, dy)
        if dx * fx + dy * fy > 0 and l <= attention.attention_range_m:
            cands.append((float(obstacle_angle(eye_z_m - ob.position[2], l)), l, ob.saliency))
    if not cands:
        return None
    if attention.choice == "nearest":
        g, l, _ = min(cands, key=lambda c: c[1])
        return g, l
    w = np.array([s * math.exp(-l / attention.saliency_distance_m) for _, l, s in cands])
    if not w.sum() > 0:
        raise NumericalError("saliency weights of the obstacles ahead sum to zero")
    w = w / w.sum()
    return float(np.dot(w, [c[0] for c in cands])), float(np.dot(w, [c[1] for c in cands]))


@dataclass
class Generated:
    """Curves of a generated scene (all on the clock ``time_s``)."""

    time_s: np.ndarray
    head_pitch: np.ndarray
    eye_pitch: np.ndarray
    along_m: np.ndarray
    ground_m: np.ndarray
    xy_m: np.ndarray  # (time, 2) position on the ground plane
    heading_rad: np.ndarray  # (time,) walking direction, from +x towards +y
    cycles: Cycles
    theta_g: np.ndarray  # per cycle (NaN: nothing attended)
    distance_m: np.ndarray  # per cycle
    head_peak: np.ndarray  # per cycle
    obstacles: list[Obstacle]
    scene: Scene
    character: Character
    attention: Attention


def generate_scene(
    scene: Scene | str,
    obstacles: Sequence[Obstacle] = (),
    character: Character | None = None,
    *,
    fps: float = 120.0,
    duration_s: float | None = None,
    start_m: float = 0.0,
    attention: Attention | None = None,
    theta_vmax_rad: float | None = None,
    path: Sequence[tuple[float, float]] | None = None,
) -> Generated:
    """Head and eye pitch of a character walking, running or climbing along a path.

    The character moves at the scene's speed from arc length ``start_m``
    along ``path`` (a polyline of ``(x, y)`` waypoints on the ground, m;
    default: the +x axis); cycles are steps of ``scene.step_time_s``. An
    obstacle counts while it is ahead along the current walking direction.
    Curves are the sum of every cycle's Gaussians (within a cycle they equal
    Eq. 9-10 up to the neighbours' tails, which keeps the curves smooth
    across cycle boundaries).

    Parameters
    ----------
    scene
        A :class:`Scene` or the name of one in :data:`SCENES`.
    obstacles
        Obstacles on the path; for ``stairs`` the step edges are added.
    character
        Character parameters (default :class:`Character`).
    fps
        Output frame rate, Hz (any rate: the model is continuous in time).
    duration_s
        Length; default: until 2 m past the last obstacle.
    attention
        Choice among several obstacles.
    theta_vmax_rad
        Override of the scene's view angle.
    path
        Ground-plane waypoints ``[(x, y), ...]``; stairs are laid along it.

    Returns
    -------
    Generated
    """
    if isinstance(scene, str):
        try:
            scene = SCENES[scene]
        except KeyError:
            raise NumericalError(f"unknown scene {scene!r}; expected {', '.join(SCENES)}") from None
    if theta_vmax_rad is not None:
        scene = replace(scene, theta_vmax_rad=float(theta_vmax_rad))
    character = character or Character()
    attention = attention or Attention()
    if not fps > 0:
        raise NumericalError(f"fps must be positive, got {fps!r}")
    waypoints = np.array(path if path is not None else [(0.0, 0.0), (1.0, 0.0)], dtype=float)
    if waypoints.ndim != 2 or waypoints.shape[1] != 2:
        raise NumericalError(f"path: expected (x, y) waypoints, got shape {waypoints.shape}")
    obs = list(obstacles) + (
        stair_obstacles(scene, waypoints if path is not None else None)
        if scene.name == "stairs"
        else []
    )
    if duration_s is None:
        if path is not None:
            total = float(np.sum(np.hypot(*np.diff(waypoints, axis=0).T)))
            far = total
        else:
            far = max([o.position[0] for o in obs], default=start_m + 5.0) + 2.0
        duration_s = max((far - start_m) / scene.speed_m_s, 2 * scene.step_time_s)
    n = int(math.floor(duration_s * fps)) + 1
    t = np.arange(n) / fps
    along = start_m + scene.speed_m_s * t
    ground = ground_height(scene, along)
    xy, heading = path_points(waypoints, along)
    n_cycles = int(math.ceil(duration_s / scene.step_time_s))
    starts = np.arange(n_cycles) * scene.step_time_s
    cycles = Cycles(starts, starts + scene.step_time_s, 1, "step", [])
    head = np.zeros(n)
    eye = np.zeros(n)
    theta_g = np.full(n_cycles, np.nan)
    dist = np.full(n_cycles, np.nan)
    peaks = np.zeros(n_cycles)
    for c, t0 in enumerate(starts):
        mid = t0 + scene.step_time_s / 2
        s_mid = start_m + scene.speed_m_s * mid
        p_mid, h_mid = path_points(waypoints, np.asarray([s_mid]))
        eye_z = float(ground_height(scene, np.asarray(s_mid))) + character.eye_height_m
        chosen = attend(p_mid[0], eye_z, obs, attention, heading_rad=float(h_mid[0]))
        if chosen is None:
            continue
        theta_g[c], dist[c] = chosen
        h_peak, _ = peak_amplitudes(chosen[0], chosen[1], character, scene.theta_vmax_rad)
        peaks[c] = float(h_peak)
        hc, ec = cycle_curves(t, t0, scene.step_time_s, [peaks[c]], character)
        head += hc
        eye += ec
    if not (np.all(np.isfinite(head)) and np.all(np.isfinite(eye))):
        raise NumericalError("generated head/eye curves are not finite; check the parameters")
    return Generated(
        t,
        head,
        eye,
        along,
        ground,
        xy,
        heading,
        cycles,
        theta_g,
        dist,
        peaks,
        obs,
        scene,
        character,
        attention,
    )
