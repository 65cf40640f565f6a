"""Shared bits of the gaze-model tests (imported by the test modules beside it)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / ".." / "shared" / "data"
PIG = DATA / "mocap" / "PiG_Motion-FlatFoot-Full.c3d"
PUPIL_GAZE = DATA / "eye" / "pupil_invisible_gaze.csv"
