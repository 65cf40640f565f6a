"""Scene pieces the SPH tests share (pytest puts this folder on sys.path; import by name)."""

from __future__ import annotations


def box(name: str, phase: str, lo: list[float], hi: list[float], temperature: float) -> dict:
    """A box body: ``phase`` between the corners ``lo`` and ``hi`` [m] at ``temperature`` [degC]."""
    return {"name": name, "phase": phase, "lo": lo, "hi": hi, "temperature": temperature}
