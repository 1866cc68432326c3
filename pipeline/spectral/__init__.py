"""spectral stage."""
