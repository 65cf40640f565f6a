"""BTF algorithms: compression, linear models, sparse sampling and reconstruction, enlargement."""
