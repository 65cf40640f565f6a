"""Cross-domain image retrieval with visual attention (de Melo, de Amo & Guliato).

Pipeline, one module per idea:

* :mod:`~retrieval.saliency`: the registry of saliency models,
  :mod:`~retrieval.saliency.gbvs` (GBVS, default) and
  :mod:`~retrieval.saliency.spectral` (spectral residual), same interface;
* :mod:`~retrieval.weights`: the matrix of weights (Algorithm 1);
* descriptors: :mod:`~retrieval.sift_pyramid` (dense SIFT, k-means vocabulary,
  spatial pyramid, VA-SP-SIFT), :mod:`~retrieval.gist`, :mod:`~retrieval.fhog`
  (FHOG, NHOG); :mod:`~retrieval.describe` computes them all for one image;
* :mod:`~retrieval.similarity`: Eq. 1 / Eq. 2 and the distances they derive from;
* :mod:`~retrieval.index`: building a ``descriptors`` index of an image tree;
* :mod:`~retrieval.search`: exact top-k (numba, BLAS, float16, Dask shards);
* :mod:`~retrieval.evaluate`: P@k, AP@k and the paper's protocol;
* :mod:`~retrieval.query`: querying with a new image, contact sheets.
"""
