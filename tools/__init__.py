"""The cgstore command line (thin: parsing, progress, printing)."""
