"""One line for a user-caused error, the same in every stage (stages/cli.py) and command (python -m bss.predict).

A fault the user can cause (bad params, missing or damaged data, a mismatched checkpoint, a NaN loss, a full
disk) already raises an error whose message names the file or key and what was expected, so the command prints
that one line and exits non-zero instead of burying it under a traceback from deep inside the code. Set
BSS_TRACEBACK=1 for the full traceback. Programming errors (TypeError, AttributeError, ...) keep theirs.
"""
from __future__ import annotations

import os
import sys
from typing import Callable

from tqdm import tqdm

from bss.errors import NonFiniteLossError  # not bss.train.loop: no stage needs torch for this

# ConfigError, DatasetError, CheckpointError and PreparedDataError are ValueErrors; DiskFullError and the
# FileNotFoundErrors of missing inputs are OSErrors; KeyError names a missing split or key.
USER_ERRORS = (ValueError, OSError, KeyError, NonFiniteLossError)
TRACEBACK_ENV = "BSS_TRACEBACK"


def call(main: Callable[[], object], name: str) -> tuple[bool, object]:
    """(True, main()); or, for a user-caused error, (False, None) after printing `<name>: <message>` on stderr."""
    try:
        return True, main()
    except USER_ERRORS as exc:
        if os.environ.get(TRACEBACK_ENV, "") not in ("", "0"):
            raise
        # KeyError's str() is the repr of its argument; its message is the argument itself.
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        for bar in list(getattr(tqdm, "_instances", ())):  # end a progress bar's line: the error gets its own
            bar.close()
        print(f"{name}: {message}", file=sys.stderr)
        return False, None
