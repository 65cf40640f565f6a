"""Direction samplings of BTF measurement devices: generated, and loaded from the Bonn tables.

A sampling is a list of directions on the upper hemisphere, each a polar
angle ``theta`` from the surface normal and an azimuth ``phi``, in radians.
The same list serves as light and as view directions on the Bonn domes
(every camera carries a flash), so a Dome I BTF has 151 x 151 images.

Dome I (Mueller et al. 2005, the UBO2014 database) has 151 directions on ten
rings of constant ``theta``; each ring is evenly spaced in ``phi`` from a
start offset. UBO2003 has 81 directions on six rings.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from cgstore.formats.errors import FormatError

#: Dome I rings: (theta [deg], number of directions, phi of the first [deg]).
DOME1_RINGS: tuple[tuple[float, int, float], ...] = (
    (0.0, 1, 0.0),
    (11.0, 6, 15.0),
    (23.5, 12, 0.0),
    (30.0, 12, 15.0),
    (37.5, 12, 0.0),
    (45.0, 18, 0.0),
    (52.5, 18, 7.5),
    (60.0, 24, 0.0),
    (67.5, 24, 7.5),
    (75.0, 24, 0.0),
)

#: UBO2003 rings: (theta [deg], number of directions, phi of the first [deg]).
UBO2003_RINGS: tuple[tuple[float, int, float], ...] = (
    (0.0, 1, 0.0),
    (15.0, 6, 0.0),
    (30.0, 12, 0.0),
    (45.0, 18, 0.0),
    (60.0, 20, 0.0),
    (75.0, 24, 0.0),
)


@dataclass(frozen=True)
class Sampling:
    """A list of hemisphere directions.

    Attributes
    ----------
    name
        Human-readable name stored in the ``sampling`` attribute of a BTF.
    theta
        (n,) polar angles from the normal [rad], in [0, pi/2].
    phi
        (n,) azimuths [rad], in [-pi, pi).
    """

    name: str
    theta: np.ndarray
    phi: np.ndarray

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def vectors(self) -> np.ndarray:
        """Unit direction vectors, shape (n, 3), z along the surface normal."""
        return direction_vectors(self.theta, self.phi)

    def subset(self, index: np.ndarray | list[int]) -> Sampling:
        """The directions at ``index`` (0-based), in that order."""
        index = np.asarray(index, dtype=np.int64)
        return Sampling(f"{self.name} subset ({index.size})", self.theta[index], self.phi[index])


def direction_vectors(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit vectors (n, 3) of polar angles ``theta`` and azimuths ``phi`` [rad].

    Examples
    --------
    >>> direction_vectors(np.array([0.0]), np.array([1.0])).round(12)
    array([[0., 0., 1.]])
    """
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def _wrap_pi(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap angles into [-pi, pi)."""
    return (angle_rad + np.pi) % (2 * np.pi) - np.pi


def ring_sampling(name: str, rings: tuple[tuple[float, int, float], ...]) -> Sampling:
    """Directions on rings of constant polar angle.

    Parameters
    ----------
    name
        Name of the sampling.
    rings
        (theta [deg], count, first phi [deg]) per ring; directions of a ring
        are ``360 / count`` degrees apart, in increasing ``phi``.

    Examples
    --------
    >>> len(ring_sampling("two rings", ((0.0, 1, 0.0), (45.0, 4, 0.0))))
    5
    """
    theta, phi = [], []
    for theta_deg, count, first_deg in rings:
        step = 360.0 / count
        theta += [theta_deg] * count
        phi += [first_deg + i * step for i in range(count)]
    return Sampling(
        name,
        np.radians(np.asarray(theta, dtype=np.float64)),
        _wrap_pi(np.radians(np.asarray(phi, dtype=np.float64))),
    )


def dome1() -> Sampling:
    """The 151-direction Dome I sampling (Bonn UBO2014 BTFs), in the device's order.

    Examples
    --------
    >>> s = dome1()
    >>> len(s), round(float(np.degrees(s.theta.max())), 1)
    (151, 75.0)
    """
    return ring_sampling("Dome I (151)", DOME1_RINGS)


def ubo2003() -> Sampling:
    """The 81-direction sampling of the Bonn UBO2003 BTFs (six rings, 15 deg apart).

    Examples
    --------
    >>> len(ubo2003())
    81
    """
    return ring_sampling("UBO2003 (81)", UBO2003_RINGS)


def load_bonn_angles(path: str | os.PathLike) -> Sampling:
    """Read a Bonn angle table: 3 x n float64, little-endian.

    Rows are ``phi`` [rad], elevation = 90 deg - ``theta`` [rad] and the
    1-based direction index. The bytes hold the n values of each row in turn
    (all ``phi``, then all elevations, then the indices; the file's README
    calls this "3 x 151 column-major", i.e. MATLAB's 151 x 3 written as is).
    Directions are returned sorted by their index.

    Parameters
    ----------
    path
        Table file, e.g. ``bonn_dome1_angles.bin``.

    Raises
    ------
    FormatError
        The size is not a multiple of 3 float64 values, the index column is
        not a permutation of 1..n, or an angle is not finite or off the
        upper hemisphere.
    """
    raw = np.fromfile(path, dtype="<f8")
    if raw.size == 0 or raw.size % 3:
        raise FormatError(
            f"{path}: expected 3 x n float64 values (phi, elevation, index), "
            f"found {raw.size} values"
        )
    table = raw.reshape(3, -1)  # row after row: phi[0..n), elevation[0..n), index[0..n)
    phi, elevation, index = table
    n = table.shape[1]
    if not np.all(np.isfinite(table)):
        raise FormatError(f"{path}: angle table holds NaN or Inf")
    order = np.argsort(index)
    if not np.array_equal(index[order], np.arange(1, n + 1, dtype=np.float64)):
        raise FormatError(f"{path}: third row must be the 1-based indices 1..{n}")
    theta = np.pi / 2 - elevation[order]
    if np.any(theta < -1e-6) or np.any(theta > np.pi / 2 + 1e-6):
        raise FormatError(
            f"{path}: elevations must lie in [0, 90] deg, found "
            f"{np.degrees(elevation.min()):.3f}..{np.degrees(elevation.max()):.3f}"
        )
    name = "Dome I (151)" if n == 151 else f"Bonn table ({n})"
    return Sampling(name, np.clip(theta, 0.0, np.pi / 2), _wrap_pi(phi[order]))


def angular_distance(a: Sampling, b: Sampling) -> np.ndarray:
    """Angle [rad] between corresponding directions of two samplings of equal length."""
    dots = np.einsum("ij,ij->i", a.vectors(), b.vectors())
    return np.arccos(np.clip(dots, -1.0, 1.0))


def nearest_directions(sampling: Sampling, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Index (0-based) of the sampling direction closest to each query direction [rad]."""
    q = direction_vectors(np.atleast_1d(theta), np.atleast_1d(phi))
    return np.argmax(q @ sampling.vectors().T, axis=1)
