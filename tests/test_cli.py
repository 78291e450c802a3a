"""stages/cli.py: a user-caused error is one line and exit 1, in every stage, without importing torch for it."""
import subprocess
import sys
from pathlib import Path

from bss.errors import NonFiniteLossError
from stages.cli import run_main

ROOT = Path(__file__).resolve().parents[1]


def test_a_non_finite_loss_is_one_line_and_exit_1(capsys):
    def main():
        raise NonFiniteLossError("loss 'abs' became nan at step 3")

    assert run_main(main) == 1
    assert capsys.readouterr().err == "test_cli: loss 'abs' became nan at step 3\n"


def test_the_training_loop_raises_the_class_the_cli_catches():
    from bss.train import loop

    assert loop.NonFiniteLossError is NonFiniteLossError


def test_tabulate_and_the_cli_import_no_torch():
    # bss/report/tables.py promises no torch import; the error handling of every stage must keep that.
    code = ("import sys, stages.cli, stages.tabulate; "
            "print(sorted(m for m in ('torch', 'bss.train.loop') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
