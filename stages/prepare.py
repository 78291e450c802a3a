"""Stage prepare_<ds>: params `datasets.<ds>` -> data/prepared/<ds>/ (atomic) + a contact sheet PNG
(bss.data.prepare; bss.report.figures.contact_sheet).

    python -m stages.prepare --dataset cs --out data/prepared/cs --figure reports/figures/prepared_cs.png
"""
from __future__ import annotations

import argparse
import time

from bss.config import ConfigError
from bss.data.prepare import prepare


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, help="datasets.<name> in params (cs, k, sn, sun)")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--out", required=True, help="prepared folder, e.g. data/prepared/cs")
    ap.add_argument("--figure", default=None, help="contact sheet PNG, e.g. reports/figures/prepared_cs.png")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: min(2, cores))")
    args = ap.parse_args(argv)
    start = time.time()
    try:
        manifest = prepare(args.dataset, args.params, args.out, args.figure, args.workers)
    except ConfigError as e:
        raise SystemExit(f"prepare: {e}") from None
    if "not_run" in manifest:
        print(f"prepare {args.dataset}: not run ({manifest['not_run']}); placeholders in {args.out}")
        return 0
    counts = ", ".join(f"{k}={v['count']}" for k, v in manifest["splits"].items())
    print(f"prepared {args.dataset} ({manifest['source']}) -> {args.out}: {counts} in {time.time() - start:.1f}s")
    return 0


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
