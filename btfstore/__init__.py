"""BTF algorithms, one sub-package per method.

============================  ==============================================================
``btfstore.factorize``        out-of-core EM-PCA / eigenspace merging, the ``btf_factors``
                              compression and its accuracy
``btfstore.sparse``           sparse acquisition and reconstruction (den Brok et al.)
``btfstore.enlarge``          enlargement from a sample region (Steinhausen et al.)
``btfstore.synthesis``        procedural materials, the BTF generator, databases
``btfstore.sampling``         direction samplings (UBO2003, Dome I) shared by all
``btfstore.preview``          PNG previews of stored BTFs
============================  ==============================================================
"""
