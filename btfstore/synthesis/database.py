"""A material database: stored BTFs with a class label each, clustered by semantic class.

Den Brok et al. (sec. 4) cluster their database by hand into nine classes
(:data:`PAPER_CLASSES`) and fit one linear model per class. A
:class:`Database` is a list of :class:`MaterialEntry` (store file, ``btf``
group, class label); labels come from the caller or from the dataset's
``material_class`` attribute (written by :func:`generate_database`).

The procedural generator knows five families
(:data:`btfstore.synthesis.materials.MATERIAL_CLASSES`);
:data:`GENERATOR_RECIPES` maps each paper class onto a family with its own
parameters, so a database with any of the nine labels can be generated.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from cgstore.formats.errors import ParameterError, where

#: The paper's nine material classes.
PAPER_CLASSES = (
    "carpet",
    "cloth",
    "gravel",
    "leather",
    "metal",
    "stone",
    "wall tile",
    "wallpaper",
    "wood",
)

#: Paper class -> (generator family, parameters) for :func:`.materials.make_material`.
GENERATOR_RECIPES: dict[str, tuple[str, dict[str, Any]]] = {
    "carpet": ("fabric", {"amplitude": 3.0}),
    "cloth": ("fabric", {"amplitude": 1.0}),
    "gravel": ("stone", {"amplitude": 6.0}),
    "leather": ("leather", {}),
    "metal": ("metal", {}),
    "stone": ("stone", {}),
    "wall tile": ("stone", {"amplitude": 0.5}),
    "wallpaper": ("fabric", {"amplitude": 0.5}),
    "wood": ("wood", {}),
}


@dataclass(frozen=True)
class MaterialEntry:
    """One stored material of a database.

    Attributes
    ----------
    path
        Store file.
    group
        Its ``btf`` group.
    label
        Class (cluster) name.
    """

    path: str
    group: str
    label: str

    @property
    def name(self) -> str:
        """``file:group``, the name recorded in a basis's ``training_material``."""
        return f"{os.path.basename(self.path)}:{self.group}"

    @property
    def ref(self) -> tuple[str, str]:
        return (self.path, self.group)


@dataclass(frozen=True)
class Database:
    """Stored BTFs with class labels.

    Examples
    --------
    >>> db = Database([MaterialEntry("a.h5", "/btf/w0", "wood"),
    ...                MaterialEntry("a.h5", "/btf/w1", "wood")])
    >>> db.classes(), len(db.cluster("wood"))
    (['wood'], 2)
    """

    entries: tuple[MaterialEntry, ...]

    def __init__(self, entries: Iterable[MaterialEntry]) -> None:
        object.__setattr__(self, "entries", tuple(entries))

    def __len__(self) -> int:
        return len(self.entries)

    def classes(self) -> list[str]:
        """Class labels in first-seen order."""
        return list(dict.fromkeys(e.label for e in self.entries))

    def cluster(self, label: str) -> list[MaterialEntry]:
        """The materials of one class.

        Raises
        ------
        ParameterError
            No material has that label.
        """
        out = [e for e in self.entries if e.label == label]
        if not out:
            raise ParameterError(
                f"no material of class {label!r} in the database; classes: "
                f"{', '.join(self.classes()) or 'none'}"
            )
        return out

    def split(self, holdout: int = 1) -> tuple[Database, Database]:
        """(training, test): the last ``holdout`` materials of each class are held out.

        Raises
        ------
        ParameterError
            A class has no more than ``holdout`` materials.
        """
        train, test = [], []
        for label in self.classes():
            members = self.cluster(label)
            if len(members) <= holdout:
                raise ParameterError(
                    f"class {label!r} has {len(members)} materials; holding out {holdout} "
                    "leaves none to fit"
                )
            train += members[: len(members) - holdout]
            test += members[len(members) - holdout :]
        return Database(train), Database(test)


def scan(
    paths: Sequence[str | os.PathLike],
    *,
    label: str | None = None,
    labels: Mapping[str, str] | None = None,
    default: str | None = None,
) -> Database:
    """Every ``btf`` dataset of the given stores, labelled.

    Parameters
    ----------
    paths
        Store files.
    label
        One class for every material (e.g. ``--cluster leather``).
    labels
        ``group or file:group -> class``, overriding the stored
        ``material_class`` attribute.
    default
        Class of materials that carry no ``material_class`` attribute.

    Raises
    ------
    ParameterError
        A store holds no ``btf`` dataset, or a material has no label.
    """
    from cgstore.formats import store

    entries = []
    for path in paths:
        path = os.fspath(path)
        infos = [i for i in store.list_datasets(path) if i.kind == "btf"]
        if not infos:
            raise ParameterError(f"{path}: holds no btf dataset to fit")
        for info in infos:
            group = "/" + info.group.strip("/")
            cls = label
            if labels is not None:
                cls = labels.get(f"{path}:{group}", labels.get(group, cls))
            if cls is None:
                with store.open_h5(path) as f:
                    cls = f[group].attrs.get("material_class")
                if isinstance(cls, bytes):
                    cls = cls.decode()
            cls = default if cls is None else cls
            if cls is None:
                raise ParameterError(
                    f"{where(path, group)}: no class label (no 'material_class' attribute); "
                    "pass default=NAME (`--cluster NAME --unlabelled`) or store a "
                    "'material_class' attribute"
                )
            entries.append(MaterialEntry(path, group, str(cls)))
    return Database(entries)


def generate_database(
    path: str | os.PathLike,
    classes: Sequence[str],
    per_class: int,
    lights: Any = None,
    views: Any = None,
    *,
    size: int = 16,
    seed: int = 0,
    overwrite: bool = False,
    compression: str = "gzip:1",
) -> Database:
    """Generate ``per_class`` procedural materials of each class into one store.

    Material ``i`` of class ``c`` is group ``btf/<c>_<i>`` with attribute
    ``material_class = c``; its seed is drawn from ``seed`` so databases are
    reproducible. Chunks are column blocks (every direction x a row of texels).

    Examples
    --------
    >>> import tempfile
    >>> from cgstore.btfstore.sampling import dome1
    >>> s = dome1().subset([0, 10, 40])
    >>> p = os.path.join(tempfile.mkdtemp(), "db.h5")
    >>> db = generate_database(p, ["wood", "metal"], 2, s, s, size=4)
    >>> len(db), db.classes()
    (4, ['wood', 'metal'])
    """
    from cgstore.formats import store

    from .generator import column_chunks, generated_btf
    from .materials import make_material

    for cls in classes:
        if cls not in GENERATOR_RECIPES:
            raise ParameterError(
                f"no generator recipe for class {cls!r}; choose from {', '.join(GENERATOR_RECIPES)}"
            )
    rng = np.random.default_rng(seed)
    path = os.fspath(path)
    datasets, entries = {}, []
    for cls in classes:
        family, params = GENERATOR_RECIPES[cls]
        for i in range(per_class):
            material = make_material(family, size, seed=int(rng.integers(2**31)), **params)
            ds = generated_btf(material, lights, views)  # lazy: rendered block by block on write
            ds.attrs["material_class"] = cls
            group = f"btf/{cls.replace(' ', '_')}_{i}"
            datasets[group] = ds
            entries.append(MaterialEntry(path, "/" + group, cls))
    chunks = None
    if datasets:
        first = next(iter(datasets.values()))
        chunks = column_chunks(first.sizes["light"], first.sizes["view"], texels=size)
    if_exists = "replace_group" if overwrite else "fail"
    store.write_datasets(
        path, datasets, if_exists=if_exists, chunks=chunks, compression=compression
    )
    return Database(entries)
