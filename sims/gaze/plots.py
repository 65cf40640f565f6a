"""Measured against model curves per cycle (the paper's Fig. 8-9), as PNG (matplotlib Agg)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from cgstore.formats.errors import SchemaError


def plot_fit(ds: Any, path: str | Path, *, max_cycles: int = 12, title: str | None = None) -> Path:
    """Plot head (and eye) pitch, measured (blue) and model (red), one panel per cycle.

    Parameters
    ----------
    ds
        A fitted trial (:func:`sims.gaze.fit.to_dataset`): needs ``head_pitch``,
        ``model_head_pitch``, ``cycle_start``/``cycle_end``; eye rows are drawn
        when ``eye_pitch`` and ``model_eye_pitch`` are present.
    path
        Output PNG (written atomically).

    Returns
    -------
    pathlib.Path
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from cgstore.formats.store import atomic_file

    head_var = str(ds.attrs.get("fit_head_variable", "head_pitch"))
    head_clock = str(ds.attrs.get("fit_head_clock", "time_mocap"))
    for v in (head_var, "model_head_pitch", "cycle_start", "cycle_end"):
        if v not in ds:
            raise SchemaError(
                f"trial {ds.attrs.get('trial', '?')!r} has no {v!r}; run `cgstore gaze fit` first"
            )
    starts = np.asarray(ds["cycle_start"].values)[:max_cycles]
    ends = np.asarray(ds["cycle_end"].values)[:max_cycles]
    rows = [("head", head_clock, head_var, "model_head_pitch", "fit_rmse_head")]
    if "eye_pitch" in ds and "model_eye_pitch" in ds:
        rows.append(("eye", "time_eye", "eye_pitch", "model_eye_pitch", "fit_rmse_eye"))
    n = max(1, starts.size)
    cols = min(n, 6)
    panel_rows = math.ceil(n / cols) * len(rows)
    fig, axes = plt.subplots(
        panel_rows, cols, figsize=(2.4 * cols, 2.0 * panel_rows), squeeze=False, sharey="row"
    )
    for r, (label, clock, meas, model, rmse) in enumerate(rows):
        t = np.asarray(ds[clock].values)
        m = np.degrees(np.asarray(ds[meas].values, float))
        f = np.degrees(np.asarray(ds[model].values, float))
        err = np.asarray(ds[rmse].values) if rmse in ds else np.full(starts.size, np.nan)
        for k, (t0, t1) in enumerate(zip(starts, ends, strict=True)):
            ax = axes[(k // cols) * len(rows) + r, k % cols]
            sel = (t >= t0) & (t <= t1)
            ax.plot(t[sel] - t0, m[sel], color="tab:blue", lw=1.2, label="measured")
            ax.plot(t[sel] - t0, f[sel], color="tab:red", lw=1.2, label="model")
            ax.set_title(f"{label} {k}: {err[k]:.2f} deg", fontsize=8)
            ax.tick_params(labelsize=7)
            if k % cols == 0:
                ax.set_ylabel(f"{label} pitch [deg]", fontsize=8)
    for ax in axes.ravel()[n * len(rows) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title or f"{ds.attrs.get('trial', '')}: measured vs model per cycle", fontsize=10)
    fig.supxlabel("time in cycle [s]", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    with atomic_file(path, overwrite=True) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return path
