"""How every stage script ends: `sys.exit(run_main(main))`.

A fault the user can cause (bad params, missing or damaged data, a mismatched checkpoint, a NaN loss, a full
disk) already raises an error whose message names the file or key and what was expected, so the stage prints
that one line and exits non-zero instead of burying it under a traceback from deep inside the code. Set
BSS_TRACEBACK=1 for the full traceback. Programming errors (TypeError, AttributeError, ...) keep theirs.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from bss.errors import NonFiniteLossError  # not bss.train.loop: no stage needs torch for this
from bss.report.timings import record_dvc_stage

# ConfigError, DatasetError, CheckpointError and PreparedDataError are ValueErrors; DiskFullError and the
# FileNotFoundErrors of missing inputs are OSErrors; KeyError names a missing split or key.
USER_ERRORS = (ValueError, OSError, KeyError, NonFiniteLossError)
TRACEBACK_ENV = "BSS_TRACEBACK"


def _stage_name(main: Callable) -> str:
    module = sys.modules.get(main.__module__)
    return Path(getattr(module, "__file__", None) or main.__module__).stem.rsplit(".", 1)[-1]


def run_main(main: Callable[[], object]) -> int:
    """Run a stage's main(); a user-caused error becomes one line `<stage>: <message>` on stderr and exit 1.
    A stage that finishes under `dvc repro` records its wall time in reports/timings.csv (bss.report.timings)."""
    start = time.perf_counter()
    try:
        result = main()
    except USER_ERRORS as exc:
        if os.environ.get(TRACEBACK_ENV, "") not in ("", "0"):
            raise
        # KeyError's str() is the repr of its argument; its message is the argument itself.
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        for bar in list(getattr(tqdm, "_instances", ())):  # end a progress bar's line: the error gets its own
            bar.close()
        print(f"{_stage_name(main)}: {message}", file=sys.stderr)
        return 1
    record_dvc_stage(time.perf_counter() - start)
    return result if isinstance(result, int) else 0
