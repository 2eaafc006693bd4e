"""lmnav: adaptive landmark-based navigation (Zeidan et al., SAB 2014) in JAX."""
__version__ = "0.1.0"
