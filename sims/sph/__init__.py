"""SPH ice melting with a particle air model (Domaradzki & Martyn 2014)."""
