"""The blocks of README.md and docs/*.md that state what a report measured, regenerated from reports/ so that
no figure in a document is copied by hand (`python -m bss.report.documents`; `make repro` and `make seeds` run
it, and tests/test_documents.py fails when a committed block differs from what the reports give).

A block sits between `<!-- begin NAME -->` and `<!-- end NAME -->`; NAME is one of BLOCKS:
- timings: the committed run's stage walls, measured and scaled to the budget's machine (reports/timings.csv);
- results: mean ± sd over the seeds of each experiment's headline numbers, beside the paper's (reports/seeds.csv);
- targets: each claim the project holds itself to, with its verdict over the seeds (reports/seeds.csv).
"""
from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Callable

from bss import seeds
from bss.io import write_text_atomic
from bss.report import paper_results, timings

EXPERIMENTS = ("sn2sn", "sun2sn", "cs2cs", "cs2k")
PAPER_MIOU = {exp: table[exp] for table in (paper_results.TABLE1, paper_results.TABLE2) for exp in table}
_BLOCK = re.compile(r"(<!-- begin (?P<name>[a-z_]+) -->\n)(?P<body>.*?)(<!-- end (?P=name) -->)", re.S)


def _records(root: Path) -> list[dict]:
    path = root / "reports" / "seeds.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; `make seeds` writes it")
    return seeds.records_from_csv(path.read_text())


def _ms(s: seeds.Spread | None, digits: int, signed: bool = False) -> str:
    if s is None:
        return "—"
    sd = "" if s.sd is None else f" ± {s.sd:.{digits}f}"
    return f"{s.mean:{'+' if signed else ''}.{digits}f}{sd}"


def timings_block(root: Path) -> str:
    return timings.summary(timings.read_rows(root / timings.TIMINGS)) + "\n"


def results_block(root: Path) -> str:
    """Two tables: segmentation and depth per experiment, ego-motion on cs2k (mean ± sd over the seeds)."""
    groups = seeds.by_experiment(_records(root))
    lines = ["| experiment | seeds | mean IoU, supervised | bootstrapped − supervised | bootstrapped − AdaBN | paper "
             "| AbsRel: supervised | bootstrapped | self-supervised | constant depth |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for exp in EXPERIMENTS:
        if exp not in groups:
            continue
        s = seeds.summary(groups[exp])
        gains = {(c.boot, c.ref): diff for c, diff, _ in seeds.gains(groups[exp])}
        gain, beyond = gains.get(("boot_miou", "sup_miou")), gains.get(("boot_miou", "adabn_miou"))
        paper = PAPER_MIOU[exp]
        lines.append(f"| {exp} | {len(groups[exp])} | {_ms(s.get('sup_miou'), 1)} | {_ms(gain, 2, signed=True)} | "
                     f"{_ms(beyond, 2, signed=True)} | "
                     f"{paper['baseline']['mean']:.1f}, {paper['delta']['mean']:+.1f} | "
                     + " | ".join(_ms(s.get(f"{p}_abs_rel"), 3) for p in ("sup", "boot", "self", "const")) + " |")
    if "cs2k" in groups:
        s = seeds.summary(groups["cs2k"])
        paper = {"boot": paper_results.TABLE4["Ours (416x128)"], "self": paper_results.TABLE4["Zhou et al."]}
        lines += ["", "| cs2k ego-motion, ATE (m) | KITTI 09 | KITTI 10 | paper: 09 | 10 |", "|---|---|---|---|---|"]
        for predictor, name in (("boot", "bootstrapped"), ("self", "self-supervised (paper: Zhou et al.)"),
                                ("cv", "straight ahead (constant velocity)")):
            published = paper.get(predictor)
            lines.append(f"| {name} | {_ms(s.get(f'{predictor}_ate09_mean'), 4)} | "
                         f"{_ms(s.get(f'{predictor}_ate10_mean'), 4)} | "
                         + (f"{published['09'][0]:.3f} | {published['10'][0]:.3f} |" if published else "— | — |"))
    return "\n".join(lines) + "\n"


def targets_block(root: Path) -> str:
    return seeds.targets_markdown(_records(root)) + "\n"


BLOCKS: dict[str, Callable[[Path], str]] = {"timings": timings_block, "results": results_block,
                                            "targets": targets_block}


def documents(root: Path) -> list[Path]:
    """README.md and every docs/*.md."""
    return [p for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))] if p.is_file()]


def rendered(path: Path, root: Path) -> str:
    """`path`'s text with each block regenerated; an unknown block name is an error naming the file."""
    def fill(match: re.Match) -> str:
        name = match["name"]
        if name not in BLOCKS:
            raise ValueError(f"{path}: unknown generated block {name!r}; expected one of {sorted(BLOCKS)}")
        return match.group(1) + BLOCKS[name](root) + match.group(4)

    return _BLOCK.sub(fill, path.read_text())


def stale(root: Path) -> list[str]:
    """'file: block' for each block whose committed text differs from what the reports give."""
    out = []
    for path in documents(root):
        fresh = {m["name"]: m["body"] for m in _BLOCK.finditer(rendered(path, root))}
        for m in _BLOCK.finditer(path.read_text()):
            if m["body"] != fresh[m["name"]]:
                out.append(f"{path.relative_to(root)}: {m['name']}")
    return out


def refresh(root: Path) -> list[Path]:
    """Rewrite every document whose blocks changed; returns those files."""
    changed = []
    for path in documents(root):
        text = rendered(path, root)
        if text != path.read_text():
            write_text_atomic(path, text)
            changed.append(path)
    return changed


if __name__ == "__main__":
    root = Path.cwd()
    if sys.argv[1:] == ["--check"]:
        found = stale(root)
        raise SystemExit(f"stale generated blocks: {', '.join(found)}; run python -m bss.report.documents"
                         if found else 0)
    for path in refresh(root):
        print(f"documents: regenerated the blocks of {path.relative_to(root)}")
