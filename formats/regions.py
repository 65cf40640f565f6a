"""The one texel-region convention of the BTF pipeline: ``x0,y0,w,h``.

A region is the rectangle of columns ``x0 : x0 + w`` and rows ``y0 : y0 + h`` of
a texture, in texels (``x`` the column, ``y`` the row, origin as stored). Every
command line option (``--region``, ``--sample-region``, ``--target-region``) and
every library argument called ``region`` takes this form: the text
``"x0,y0,w,h"``, a 4-tuple in that order, or a :class:`Region`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import ParameterError

#: How a region is written (messages and help texts).
REGION_FORMAT = "x0,y0,w,h"


@dataclass(frozen=True)
class Region:
    """A rectangle of texels: columns ``x0:x0+w``, rows ``y0:y0+h``."""

    x0: int
    y0: int
    w: int
    h: int

    @property
    def ys(self) -> slice:
        """The rows, as a slice."""
        return slice(self.y0, self.y0 + self.h)

    @property
    def xs(self) -> slice:
        """The columns, as a slice."""
        return slice(self.x0, self.x0 + self.w)

    def inside(self, height: int, width: int) -> bool:
        """Whether the region lies within a ``height`` x ``width`` texture."""
        return (
            self.x0 >= 0
            and self.y0 >= 0
            and self.w >= 1
            and self.h >= 1
            and self.x0 + self.w <= width
            and self.y0 + self.h <= height
        )

    def as_text(self) -> str:
        """The ``x0,y0,w,h`` text form (what :func:`parse_region` reads)."""
        return f"{self.x0},{self.y0},{self.w},{self.h}"


def parse_region(text: str | Region | tuple[int, int, int, int], what: str = "region") -> Region:
    """``"x0,y0,w,h"`` (or a 4-tuple in that order) -> :class:`Region`.

    Parameters
    ----------
    text
        The region.
    what
        Its name in messages (e.g. ``"--sample-region"``).

    Raises
    ------
    ParameterError
        Not four integers, a negative origin or an empty size.

    Examples
    --------
    >>> parse_region("8, 0, 16, 16")
    Region(x0=8, y0=0, w=16, h=16)
    """
    if isinstance(text, Region):
        return text
    try:
        values = (
            [int(v) for v in text.split(",")] if isinstance(text, str) else [int(v) for v in text]
        )
    except (TypeError, ValueError):
        raise ParameterError(
            f"{what} must be {REGION_FORMAT} (four integers), got {text!r}"
        ) from None
    if len(values) != 4:
        raise ParameterError(f"{what} must have 4 values {REGION_FORMAT}, got {text!r}")
    region = Region(*values)
    if region.w < 1 or region.h < 1 or region.x0 < 0 or region.y0 < 0:
        raise ParameterError(f"{what} {text!r}: x0, y0 must be >= 0 and w, h >= 1")
    return region


def check_region(region: Region, height: int, width: int, what: str, location: str) -> None:
    """Raise :class:`ParameterError` if ``region`` is not inside ``height`` x ``width``.

    ``location`` (a file and group, see :func:`~.errors.where`) starts the message.
    """
    if not region.inside(height, width):
        raise ParameterError(
            f"{location}: {what} {REGION_FORMAT}={region.as_text()} lies outside the texture "
            f"of {width} x {height} texels (x 0..{width}, y 0..{height}); choose a region "
            "inside it"
        )
