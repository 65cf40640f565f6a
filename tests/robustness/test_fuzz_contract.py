"""Mutation fuzz over every registered reader: exit 0 or one clear line, nothing else.

CI runs :data:`CI_CASES` deterministic cases (a few per seed and mutation) in two
bounded child processes; ``pytest -m fuzz`` runs :data:`LONG_CASES`, and
``python tests/robustness/fuzz_runner.py --cases N`` any number.
"""

from __future__ import annotations

import pytest
from fuzz_corpus import MUTATIONS, build_seeds, make_cases
from fuzz_runner import OK_OUTCOMES, failures, run_cases, summarize

CI_CASES = 2 * 26
LONG_CASES = 3000


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return build_seeds(tmp_path_factory.mktemp("seeds"))


def test_the_corpus_covers_every_registered_reader(seeds):
    from cgstore.formats import registry

    readable = {n for n, f in registry.formats().items() if f.read is not None}
    # btf_images reads a folder: one of its images is damaged, the others stay intact
    assert readable == {s.reader for s in seeds}


def test_cases_are_deterministic(seeds, tmp_path):
    from fuzz_corpus import materialize

    def damaged(case, root):
        path = materialize(case, root)  # a folder seed gives its folder, a tree seed its tree
        if case.seed.tree is not None:
            return (path / case.seed.path.relative_to(case.seed.tree)).read_bytes()
        return (path / case.seed.path.name if path.is_dir() else path).read_bytes()

    a = make_cases(seeds, 2 * len(seeds), global_seed=3)
    b = make_cases(seeds, 2 * len(seeds), global_seed=3)
    assert [damaged(c, tmp_path / "a") for c in a] == [damaged(c, tmp_path / "b") for c in b]
    assert {c.mutation for c in a} <= set(MUTATIONS)


def _check(results):
    summary = summarize(results)
    bad = failures(results)
    assert not bad, f"{len(bad)} cases broke the contract ({summary['outcomes']}):\n" + "\n".join(
        bad[:20]
    )
    assert set(summary["outcomes"]) <= set(OK_OUTCOMES)


def test_damaged_files_exit_0_or_one_line_naming_the_file(seeds, tmp_path):
    cases = make_cases(seeds, max(CI_CASES, 2 * len(seeds)), global_seed=0)
    results = run_cases(cases, tmp_path, batch_size=(len(cases) + 1) // 2, jobs=2)
    assert len(results) == len(cases)
    _check(results)


@pytest.mark.fuzz
def test_thousands_of_damaged_files(seeds, tmp_path):
    cases = make_cases(seeds, LONG_CASES, global_seed=1)
    _check(run_cases(cases, tmp_path, batch_size=100, jobs=2))
