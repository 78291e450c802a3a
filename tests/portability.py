"""`make test-portability`: the whole suite at 1 and 2 threads, each with numpy's and torch's dispatch at their
defaults and at their baselines, one run after another; then reports/test_margins.md, the margin of every
threshold on a training outcome (the `bound` fixture) in each setting. About 4x `make test`.

    python tests/portability.py [pytest args, e.g. tests/test_train_stages.py]
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = {"ATEN_CPU_CAPABILITY": "default", "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"}
SETTINGS = {"1 thread": {"OMP_NUM_THREADS": "1"}, "2 threads": {"OMP_NUM_THREADS": "2"},
            "1 thread, baselines": {"OMP_NUM_THREADS": "1", **BASELINE},
            "2 threads, baselines": {"OMP_NUM_THREADS": "2", **BASELINE}}
REPORT = ROOT / "reports" / "test_margins.md"


def main(pytest_args: list[str]) -> int:
    rows, outcomes = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, env in SETTINGS.items():
            margins = Path(tmp) / f"{len(outcomes)}.jsonl"
            cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *(pytest_args or ["tests"])]
            print(f"== {label}: {' '.join(f'{k}={v}' for k, v in env.items())}", flush=True)
            done = subprocess.run(cmd, cwd=ROOT, env={**os.environ, **env, "BSS_MARGINS": str(margins)},
                                  capture_output=True, text=True)
            summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr[-500:]
            outcomes[label] = (done.returncode, summary)
            print(summary, flush=True)
            if margins.exists():
                rows += [{**json.loads(line), "setting": label} for line in margins.read_text().splitlines()]
            REPORT.write_text(table(rows, outcomes))  # after each setting: an interrupted run keeps what it has
    print(f"wrote {REPORT.relative_to(ROOT)}")
    return max(code for code, _ in outcomes.values())


def table(rows: list[dict], outcomes: dict) -> str:
    """Markdown: per bounded quantity, measured / limit in each setting (below 1 passes) and the worst."""
    labels = list(SETTINGS)
    keys = list(dict.fromkeys((r["test"], r["name"]) for r in rows))
    ratio = {(r["test"], r["name"], r["setting"]): r["ratio"] for r in rows}
    lines = ["# Test margins across threads and SIMD dispatch",
             "",
             "Written by `make test-portability` (tests/portability.py): measured / limit of every threshold on a "
             "training outcome (below 1 passes; the closer to 1, the thinner the margin). Baselines: "
             f"{' '.join(f'{k}={v}' for k, v in BASELINE.items())}.",
             "",
             "| test | quantity | " + " | ".join(labels) + " | worst |",
             "|---|---|" + "---:|" * (len(labels) + 1)]
    for test, name in keys:
        values = [ratio.get((test, name, label)) for label in labels]
        shown = [f"{v:.3f}" if v is not None else "not run" for v in values]
        worst = max(v for v in values if v is not None)
        lines.append(f"| {test.split('::')[-1]} | {name} | " + " | ".join(shown) + f" | {worst:.3f} |")
    lines += ["", "| setting | pytest |", "|---|---|"]
    lines += [f"| {label} | {summary} |" for label, (_, summary) in outcomes.items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
