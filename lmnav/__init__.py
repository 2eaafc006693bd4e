"""lmnav: adaptive landmark-based navigation (Zeidan et al., SAB 2014) in JAX."""
from lmnav import _xla_cpu  # noqa: F401  (faster CPU lowering of jax.random's hash; same numbers)

__version__ = "0.1.0"
