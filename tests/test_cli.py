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


def test_an_error_raised_under_an_open_progress_bar_starts_its_own_line(capsys):
    """prepare's bar is open when a damaged pose file is found: the error must not be glued to the bar's line."""
    from tqdm import tqdm

    from bss.config import ConfigError

    def main():
        bar = tqdm(total=10, desc="prepare k")  # stderr, as the stages' bars
        bar.update(3)
        raise ConfigError("05.txt, line 10: expected 12 finite floats")

    assert run_main(main) == 1
    err = capsys.readouterr().err
    assert "\ntest_cli: 05.txt, line 10: expected 12 finite floats\n" in err and "3/10" in err
    assert err.endswith("\n") and err.count("test_cli:") == 1
