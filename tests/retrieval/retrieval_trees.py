"""Image trees for the retrieval tests: symlinks to the shared PACS subset, never copies."""

from __future__ import annotations

from pathlib import Path

PACS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "images" / "pacs_subset"


def pacs_files(domain: str, label: str, n: int) -> list[Path]:
    files = sorted((PACS / domain / label).iterdir())[:n]
    if len(files) < n:
        raise RuntimeError(f"PACS subset missing: expected {n} images in {PACS / domain / label}")
    return files


def make_tree(root: Path, domains=("photo", "sketch"), labels=("dog", "house"), n=2) -> Path:
    """``root/domain/label/file`` symlinks to real PACS images."""
    for d in domains:
        for lab in labels:
            (root / d / lab).mkdir(parents=True, exist_ok=True)
            for f in pacs_files(d, lab, n):
                (root / d / lab / f.name).symlink_to(f.resolve())
    return root
