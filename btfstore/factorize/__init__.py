"""Out-of-core factorisation of stored BTFs (the ``btf_factors`` compression).

The BTF as a matrix of column blocks (:mod:`.matrix`), read through a per-process
block cache (:mod:`.block_cache`) and mapped over texel-row ranges by a runner
(:mod:`.distributed`, in process or on ``dask.distributed``); EM-PCA (:mod:`.empca`)
and eigenspace merging (:mod:`.merge`) fit the factors, :mod:`.compress` writes
them, :mod:`.accuracy` measures their reconstruction error.
"""
