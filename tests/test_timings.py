"""reports/timings.csv: one row per stage, replaced when the stage reruns, written only under `dvc repro`."""
import pytest

import bss.report.timings as timings


@pytest.fixture(autouse=True)
def no_training_noted(monkeypatch):
    monkeypatch.setattr(timings, "_training", [])


def test_a_rerun_replaces_its_row_and_keeps_the_others_in_order(tmp_path):
    path = tmp_path / "timings.csv"
    timings.record_stage("prepare_cs", 12.0, path)
    timings.note_training(300, 60.0, 2)
    timings.note_training(150, 15.0, 2)  # a second run in the same process: the pose warm-up
    timings.record_stage("bootstrap_cs2k", 80.0, path)
    timings.record_stage("prepare_cs", 10.5, path)
    rows = timings.read_rows(path)
    assert [r["stage"] for r in rows] == ["prepare_cs", "bootstrap_cs2k"]
    assert rows[0]["wall_s"] == "10.5"
    assert (rows[1]["train_steps"], rows[1]["train_s"], rows[1]["steps_per_s"], rows[1]["cpu_threads"]) == \
        ("450", "75.0", "6.00", "2")
    text = timings.table(rows)
    assert "| bootstrap_cs2k | 80.0 | 88% | 450 | 6.00 | 2 |" in text and "90.5 (1.5 min)" in text


def test_only_a_stage_run_by_dvc_records_and_rank_zero_alone(tmp_path, monkeypatch):
    monkeypatch.delenv("DVC_STAGE", raising=False)
    monkeypatch.chdir(tmp_path)  # where DVC runs the stage command: the project, or an experiment's copy of it
    monkeypatch.setenv("DVC_ROOT", str(tmp_path / "parent"))  # what `dvc exp run --temp` sets: not written to
    assert timings.record_dvc_stage(1.0) is None
    monkeypatch.setenv("DVC_STAGE", "eval_cs2k")
    monkeypatch.setenv("RANK", "1")
    assert timings.record_dvc_stage(1.0) is None
    monkeypatch.setenv("RANK", "0")
    written = tmp_path / "reports" / "timings.csv"
    assert timings.record_dvc_stage(2.0) == written
    assert not (tmp_path / "parent").exists()
    assert [(r["stage"], r["wall_s"], r["train_steps"]) for r in timings.read_rows(written)] == [("eval_cs2k", "2.0", "")]


def test_a_file_of_other_columns_is_named_and_kept(tmp_path):
    path = tmp_path / "timings.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=f"{path}: expected the columns stage"):
        timings.record_stage("prepare_cs", 1.0, path)
    assert path.read_text() == "a,b\n1,2\n"


def test_a_file_from_before_a_column_was_added_gets_it_blank(tmp_path):
    path = tmp_path / "timings.csv"
    older = [c for c in timings.COLUMNS if c not in ("peak_rss_mib", "worker_peak_rss_mib")]
    path.write_text(",".join(older) + "\n" + ",".join("eval_cs2k" if c == "stage" else "1" for c in older) + "\n")
    rows = timings.read_rows(timings.record_stage("prepare_cs", 1.0, path))
    assert [r["stage"] for r in rows] == ["eval_cs2k", "prepare_cs"] and rows[0]["peak_rss_mib"] == ""


def test_each_row_names_the_cpu_and_the_simd_levels(tmp_path, monkeypatch):
    import torch  # noqa: F401  (a training stage has torch loaded: its level is in the row)

    from bss import cpu_pins

    for name, value in cpu_pins.PINS.items():
        monkeypatch.setenv(name, value)
    path = timings.record_stage("supervise_cs", 5.0, tmp_path / "timings.csv")
    (row,) = timings.read_rows(path)
    assert row["cpu_model"] == cpu_pins.cpu_model() != ""
    assert row["numpy_simd"] == cpu_pins.numpy_simd() and row["numpy_simd"].split()[0].startswith(("X86_V", "NEON"))
    assert row["torch_simd"] == torch.backends.cpu.get_cpu_capability()
    assert row["cpu_pins"] == "ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 MKL_CBWR=AVX2"
    assert f"{row['cpu_model']}, numpy {row['numpy_simd']}" in timings.table([row])


def test_each_row_records_peak_memory(tmp_path):
    """This process's peak resident memory (at least the ~100 MiB that python, numpy and torch take), and its
    largest child's once a child has run."""
    import resource
    import subprocess
    import sys

    import numpy as np

    subprocess.run([sys.executable, "-c", "import numpy; a = numpy.ones(50_000_000)"], check=True)  # ~400 MB
    hold = np.ones(10_000_000)  # noqa: F841  80 MB resident here
    (row,) = timings.read_rows(timings.record_stage("prepare_cs", 1.0, tmp_path / "timings.csv"))
    assert float(row["peak_rss_mib"]) == pytest.approx(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                                                       abs=1) and float(row["peak_rss_mib"]) > 100
    assert float(row["worker_peak_rss_mib"]) > 380


def test_the_total_is_scaled_to_the_budgets_machine_by_supervise_cs_rate(tmp_path):
    """Stage walls 100 + 300 s on a machine where supervise_cs trains at 7.74 steps/s, twice the reference
    3.87: the budget's machine would have taken 800 s."""
    path = tmp_path / "timings.csv"
    timings.note_training(600, 600 / 7.74, 2)
    timings.record_stage("supervise_cs", 100.0, path)
    timings.record_stage("bootstrap_cs2k", 300.0, path)
    rows = timings.read_rows(path)
    assert timings.scaled_total_s(rows) == pytest.approx(400 * 7.74 / timings.REFERENCE_STEPS_PER_S, rel=1e-3)
    assert "| **total scaled to supervise_cs at 3.87 steps/s** | 800.0 (13.3 min) |" in timings.table(rows)
    assert "took 400 s (6.7 min) of stage walls" in timings.summary(rows) and ": 800 s (13.3 min)" in timings.summary(rows)
    assert timings.scaled_total_s(rows[1:]) is None  # no supervise_cs row: nothing to scale by
    assert timings.summary(rows[1:]).endswith("; no supervise_cs row to scale it to the budget's machine by.")
