"""The retrieval benchmark's evaluation part: tables with intervals, AP-divisor fit, faithfulness.

Used by ``benchmarks/retrieval.py``; kept apart so each file holds one idea.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

#: The paper's six methods, in the order of its tables.
PAPER_METHODS = ("spsift", "va-spsift", "gist", "va-gist", "nhog", "va-nhog")


def evaluation_tables(index: Path, display: dict, evaluate, seed: int = 0) -> dict:
    """Tables 1-3 shape with 95% intervals, per-domain VA gains with paired tests, AP fits."""
    ks = (10, 30)
    ev = evaluate(index, ks=ks, methods=PAPER_METHODS, seed=seed)
    tables = []
    for dom in dict.fromkeys(r.query_domain for r in ev.rows):
        sub = [r for r in ev.rows if r.query_domain == dom]
        table = []
        for r in sub:
            row = {"method": display[r.method]}
            for k in ks:
                lo, hi = r.interval[f"P@{k}"]
                row[f"P@{k}"] = f"{r.precision[k]:.3f} [{lo:.3f}, {hi:.3f}]"
                lo, hi = r.interval[f"AP@{k}"]
                row[f"AP@{k}"] = f"{r.average_precision[k]:.3f} [{lo:.3f}, {hi:.3f}]"
            table.append(row)
        tables.append({"query_domain": dom, "queries": sub[0].n_queries, "rows": table})
    gains = [
        {
            "query domain": c.query_domain,
            "descriptor": display[c.descriptor],
            "metric": c.metric,
            "gain [95% CI]": f"{c.gain:+.3f} [{c.gain_low:+.3f}, {c.gain_high:+.3f}]",
            "p randomisation": c.p_randomisation,
            "p t-test": c.p_t_test,
        }
        for c in ev.comparisons
        if c.metric == "P@10"
    ]
    return {
        "tables": tables,
        "va_gain": gains,
        "comparisons": ev.to_json()["comparisons"],
        "settings": ev.settings,
        "ap_fit": ap_normalisation_fit(index, evaluate, seed),
    }


#: AP@30 / AP@10 of the paper's tables (UFU-DDD, no distractors; 6 methods x 3 query domains).
PAPER_AP = {
    "photo": [(0.46, 0.29), (0.64, 0.39), (0.58, 0.36), (0.79, 0.46), (0.53, 0.35), (0.83, 0.50)],
    "sketch": [(0.31, 0.20), (0.43, 0.25), (0.43, 0.26), (0.57, 0.34), (0.41, 0.26), (0.65, 0.41)],
    "painting": [
        (0.38, 0.24),
        (0.50, 0.31),
        (0.44, 0.26),
        (0.58, 0.34),
        (0.43, 0.28),
        (0.60, 0.37),
    ],
}


def ap_normalisation_fit(index: Path, evaluate, seed: int = 0) -> list[dict]:
    """Which AP@k divisor the paper's numbers fit: the bound and the @30/@10 ratio.

    With R = 49 relevant images per query (UFU-DDD: 50 per class), AP@10 / R
    can never exceed 10 / 49 = 0.204, yet the paper reports up to 0.83; the two
    other divisors are compared by the ratio AP@30 / AP@10 measured here.
    """
    paper = [b / a for rows in PAPER_AP.values() for a, b in rows]
    paper_max10 = max(a for rows in PAPER_AP.values() for a, _ in rows)
    out = []
    for norm in ("R", "min(k,R)", "hits"):
        ev = evaluate(  # VA-SP-SIFT left out here: it re-describes every query
            index,
            ks=(10, 30),
            methods=tuple(m for m in PAPER_METHODS if m != "va-spsift"),
            ap_normalisation=norm,
            n_resamples=200,
            seed=seed,
        )
        ratios = [r.average_precision[30] / r.average_precision[10] for r in ev.rows]
        top10 = max(r.average_precision[10] for r in ev.rows)
        out.append(
            {
                "AP divisor": norm,
                "AP@30/AP@10 measured (median)": float(np.median(ratios)),
                "AP@30/AP@10 paper (median)": float(np.median(paper)),
                "largest AP@10 measured": top10,
                "largest AP@10 possible with R=49": 10 / 49 if norm == "R" else 1.0,
                "paper's largest AP@10": paper_max10,
            }
        )
    return out


#: Faithful choices: name, paper, reference implementation, cgstore before, the Parameters
#: change that reverts it, and the stored arrays that change.
CHOICES = (
    (
        "GBVS normalisation and borders",
        "GBVS (Harel et al. 2007)",
        "MATLAB release: A.^1.5 (normalizationType 1), attenuateBordersGBVS 13 px (Gabor) / 4 px",
        "graph normalisation chain, no border attenuation",
        {"gbvs_release": False},
        ("weights",),
    ),
    (
        "GIST grey image",
        "GIST (LMgist)",
        "LMgist: mean of RGB, rescaled to 0-255 before prefiltering",
        "ITU-R 601 luminance, no rescale",
        {"gist_grey": "luminance", "gist_rescale": False},
        ("gist",),
    ),
    (
        "HOG cell grid",
        "625 cells of 8 x 8 px, 25 x 25 grid, 31 bins",
        "VLFeat vl_hog (UoCTTI): 25 x 25 cells at 200 px",
        "voc-release / dlib grid: 23 x 23 (border cells dropped)",
        {"hog_grid": "voc"},
        ("nhog", "weights"),
    ),
)
FAITHFUL_METHODS = ("gist", "va-gist", "nhog", "va-nhog")


def faithfulness(index: Path, tmp: Path, seed: int = 0) -> list[dict]:
    """P@10 of each faithful choice against the previous one, on the same images.

    For each choice the arrays it changes (GIST, NHOG or the matrices of
    weights) are recomputed for the images of ``index`` with that one setting
    reverted, the others copied, and written as a second index; both are
    evaluated with the same queries, and the P@10 difference (faithful minus
    previous, mean over the query domains) is reported per method.
    """
    from dataclasses import replace

    from cgstore.retrieval.describe import gist_of, raw_weights
    from cgstore.retrieval.evaluate import DISPLAY, evaluate
    from cgstore.retrieval.fhog import fhog, nhog
    from cgstore.retrieval.imageio import read_image, resize_square
    from cgstore.retrieval.index import read_index, write_index

    def redescribe(src: str, p, part: str) -> np.ndarray:
        img = resize_square(read_image(src), p.image_size)
        if part == "weights":
            return raw_weights(p.saliency_function()(img), p)
        if part == "gist":
            return gist_of(img, p)
        return nhog(fhog(img, p.hog_cell, p.hog_grid).reshape(-1, 31))

    params, a = read_index(index)
    base = evaluate(index, ks=(10,), methods=FAITHFUL_METHODS, n_resamples=1000, seed=seed)
    rows = []
    for name, paper, reference, before, change, parts in CHOICES:
        old = replace(params, descriptors=("gist", "nhog"), **change)
        t0 = time.perf_counter()
        arrays = {k: a[k] for k in ("label", "domain", "source", "checksum", "gist", "nhog")}
        arrays["weights"] = a["weights"]
        for part in parts:
            arrays[part] = np.stack([redescribe(str(s), old, part) for s in a["source"]])
        path = tmp / f"variant_{len(rows)}.h5"
        write_index(path, old, arrays, compression="none")
        ev = evaluate(path, ks=(10,), methods=FAITHFUL_METHODS, n_resamples=1000, seed=seed)
        effect = {}
        for m in FAITHFUL_METHODS:
            now = np.mean([r.precision[10] for r in base.rows if r.method == m])
            was = np.mean([r.precision[10] for r in ev.rows if r.method == m])
            effect[m] = now - was
        rows.append(
            {
                "choice": name,
                "paper": paper,
                "reference implementation": reference,
                "cgstore": "as the reference (default)",
                "cgstore before": before,
                "P@10 effect (default minus before)": ", ".join(
                    f"{DISPLAY[m]} {v:+.3f}" for m, v in effect.items()
                ),
                "effect": effect,
                "seconds": time.perf_counter() - t0,
            }
        )
        print(f"  {name}: {rows[-1]['P@10 effect (default minus before)']}", flush=True)
    return rows
