"""lmnav: adaptive landmark-based navigation (Zeidan et al., SAB 2014) in JAX."""
from lmnav import _xla_cpu  # noqa: F401  (faster CPU lowering of jax.random's hash; same numbers)
from lmnav import _xla_gpu  # noqa: F401  (XLA:GPU command buffers: fewer launches; same numbers)

__version__ = "0.1.0"
