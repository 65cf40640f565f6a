"""Sparse BTF acquisition and reconstruction (den Brok et al.).

Linear models of ABRDFs / ABTF patches per cluster (:mod:`.linear_models`) and over
all clusters (:mod:`.global_model`), the sampling plans that keep the measured
system well conditioned (:mod:`.sampling_plans`, :mod:`.kappa_tracking`,
:mod:`.eigen_counts`), the measurements (:mod:`.measurements`, :mod:`.patches`), the
least-squares reconstruction (:mod:`.solve`, :mod:`.reconstruct`) and its errors
(:mod:`.accuracy`).
"""
