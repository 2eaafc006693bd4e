"""I/O layer: result files (stats.json, trials.csv, text tables), orbax checkpoints, figures.

``lmnav.io.plots`` imports matplotlib; import it explicitly (``from lmnav.io import plots``) so that
the results and checkpoint helpers stay cheap to import.
"""

from lmnav.io.results import (
    atomic_write_bytes,
    atomic_write_text,
    format_table,
    read_stats,
    read_trials_csv,
    summarize,
    write_stats,
    write_trials_csv,
)

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "format_table",
    "read_stats",
    "read_trials_csv",
    "summarize",
    "write_stats",
    "write_trials_csv",
]
