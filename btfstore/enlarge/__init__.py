"""BTF enlargement from a fully measured sample region (Steinhausen et al.).

The inputs (:mod:`.inputs`: crops, the sample's SVD) and constraints
(:mod:`.constraints`), texture synthesis of the component images
(:mod:`.texture_optimisation`, :mod:`.patch_search`, :mod:`.statistical_synthesis`),
the constrained QP (:mod:`.constrained_qp`), the pipeline (:mod:`.pipeline`) and its
error measures (:mod:`.error`).
"""
