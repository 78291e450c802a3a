"""How every stage script ends: `sys.exit(run_main(main))`: a user-caused error is one line (bss.cli), and a
stage that finishes under `dvc repro` records its wall time (bss.report.timings)."""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable

from bss import cli
from bss.report.timings import record_dvc_stage


def _stage_name(main: Callable) -> str:
    module = sys.modules.get(main.__module__)
    return Path(getattr(module, "__file__", None) or main.__module__).stem.rsplit(".", 1)[-1]


def run_main(main: Callable[[], object]) -> int:
    """Run a stage's main(); a user-caused error becomes one line `<stage>: <message>` on stderr and exit 1.
    A stage that finishes under `dvc repro` records its wall time in reports/timings.csv (bss.report.timings)."""
    start = time.perf_counter()
    ok, result = cli.call(main, _stage_name(main))
    if not ok:
        return 1
    record_dvc_stage(time.perf_counter() - start)
    return result if isinstance(result, int) else 0
