"""README's promises: its Python example runs, and .ci/run calls its test command verbatim."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_python_example_runs(tmp_path, monkeypatch):
    (code,) = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    np.testing.assert_allclose(
        namespace["total"], namespace["reflectance"].astype(np.float64).sum(), rtol=1e-10
    )
    assert namespace["ds"].reflectance.data.chunksize == (1, 1, 3, 64, 64)
    namespace["tree"].close()
    namespace["plain"].close()


def test_ci_runs_the_readme_test_command():
    block = README.split("## Quick start", 1)[1].split("```", 2)[1]
    commands = [line for line in block.splitlines() if line.startswith("python3 ")]
    assert len(commands) == 2, commands
    install_demo, install_test = commands
    assert install_demo.endswith("cgstore demo")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert install_test in ci
