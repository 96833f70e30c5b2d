"""Hydra callbacks of the training app (``hydra.callbacks`` in ``rltorch/conf/config.yaml``).

:class:`FreshSweepDirectory`: a multirun starts only in a sweep directory that holds nothing yet.
Hydra numbers a sweep's jobs 0, 1, ... and writes each job's ``.hydra/`` files and the sweep's
``multirun.yaml`` before a job starts, so a second multirun pointed at the same
``hydra.sweep.dir`` would overwrite the first one's records (its runs would refuse to start in
directories that hold a run, but too late for those files). Importing this module imports no torch.
"""

from __future__ import annotations

import sys
from pathlib import Path

from hydra.experimental.callback import Callback


class FreshSweepDirectory(Callback):
    """Refuses a multirun whose ``hydra.sweep.dir`` already holds files: one ``error:`` line, exit 2."""

    def on_multirun_start(self, config, **kwargs) -> None:
        sweep = Path(str(config.hydra.sweep.dir))
        if sweep.is_dir() and any(sweep.iterdir()):
            held = "a sweep (multirun.yaml)" if (sweep / "multirun.yaml").is_file() else "files"
            print(
                f"error: hydra.sweep.dir={sweep} already holds {held}; give the multirun a new hydra.sweep.dir "
                f"(or continue one of its runs with resume=<its run directory>)",
                file=sys.stderr,
                flush=True,
            )
            raise SystemExit(2)
