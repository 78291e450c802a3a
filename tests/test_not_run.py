"""A dataset the user does not have (`datasets.<ds>.source: none`): its prepare stage and every stage downstream
write "not run" placeholders for each output dvc.yaml declares, and tabulate marks those rows "not run"."""
import importlib
import json
from pathlib import Path

from bss import not_run
from bss.report import tables
from conftest import write_params

REASON = not_run.absent_dataset("sn")


def stage(name: str):
    return importlib.import_module(f"stages.{name}").main


def test_prepare_of_an_absent_dataset_writes_a_placeholder_and_its_figure(tmp_path):
    params = write_params(tmp_path / "params.yaml", {"datasets.sn.source": "none"})
    out, figure = tmp_path / "prepared" / "sn", tmp_path / "prepared_sn.png"
    assert stage("prepare")(["--dataset", "sn", "--params", str(params), "--out", str(out), "--figure", str(figure)]) == 0
    assert json.loads((out / not_run.MARKER).read_text()) == {"not_run": REASON}
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not (out / "manifest.json").exists()
    assert not_run.reason(None, tmp_path, out) == REASON and not_run.reason(tmp_path) is None


def test_training_freeze_and_eval_stages_pass_the_reason_on_to_every_output(tmp_path):
    params = str(write_params(tmp_path / "params.yaml", {"datasets.sn.source": "none"}))
    data = tmp_path / "prepared" / "sn"
    not_run.write_placeholders(REASON, folders=[data])
    m, live, curves = tmp_path / "models", tmp_path / "live", tmp_path / "curves"
    stage("supervise")(["--dataset", "sn", "--data", str(data), "--imported", str(tmp_path / "imported"),
                        "--out", str(m / "supervise_sn"), "--live", str(live / "supervise_sn"),
                        "--curves", str(curves / "supervise_sn.png"), "--params", params])
    stage("freeze")(["--dataset", "sn", "--checkpoint", str(m / "supervise_sn"), "--out", str(m / "freeze_sn")])
    stage("bootstrap")(["--exp", "sn2sn", "--data", str(data), "--init", str(m / "supervise_sn"), "--teacher",
                        str(m / "freeze_sn"), "--out", str(m / "bootstrap_sn2sn"), "--live", str(live / "boot"),
                        "--params", params])
    metrics = tmp_path / "metrics" / "sn2sn.json"
    result = stage("evaluate")(["--exp", "sn2sn", "--data", str(data), "--sup", str(m / "supervise_sn"), "--boot",
                                str(m / "bootstrap_sn2sn"), "--metrics", str(metrics), "--out",
                                str(tmp_path / "eval" / "sn2sn"), "--figures", str(tmp_path / "figures"),
                                "--params", params])
    record = {"not_run": REASON}
    assert result == record
    for folder in (m / "supervise_sn", m / "freeze_sn", m / "bootstrap_sn2sn", live / "supervise_sn",
                   live / "supervise_sn" / "plots" / "metrics", tmp_path / "eval" / "sn2sn", tmp_path / "figures"):
        assert json.loads((folder / not_run.MARKER).read_text()) == record, folder
    for path in (live / "supervise_sn" / "metrics.json", metrics, tmp_path / "eval" / "sn2sn" / "info.json"):
        assert json.loads(path.read_text()) == record, path
    assert (curves / "supervise_sn.png").read_bytes()[:4] == b"\x89PNG"


def test_tabulate_marks_a_not_run_experiment_in_every_cell_and_gives_its_reason(tmp_path):
    metrics, info = tmp_path / "metrics", tmp_path / "eval"
    for exp in ("sn2sn", "sun2sn", "cs2cs", "cs2k"):
        not_run.write_placeholders(REASON, files=[metrics / f"{exp}.json", info / exp / "info.json"])
    reports = tables.load_reports(metrics, info)
    assert reports["sn2sn"] == {"metrics": {}, "info": {}, "not_run": REASON}
    built = {t.name: t for t in tables.build_tables(reports)}
    assert set(built) == {"table1", "table2", "table3", "table4"}  # no diagnostics without numbers
    for name, table in built.items():
        ours = [line for line in table.markdown.splitlines() if line.startswith("| ours")]
        assert ours and all("not run" in line and "—" not in line for line in ours), name
        assert any(f"not run ({REASON})" in line for line in table.made_from), name
    assert built["table1"].frame.query("numbers == 'ours'")["Mean"].isna().all()  # CSV cells stay empty


def test_a_real_run_removes_the_placeholders_a_run_without_the_data_left(tmp_path, tiny_data):
    """The dataset given back after a not-run: DVC removes the declared outputs but not reports/live/<stage>/, whose
    placeholder the real run must remove itself (freeze's and evaluate's folders are cleared alike)."""
    params = str(write_params(tmp_path / "params.yaml", {"supervise.steps": 2}))
    m, live = tmp_path / "models", tmp_path / "live" / "supervise_sn"
    stale = [m / "supervise_sn", live, live / "plots" / "metrics", m / "freeze_sn"]
    not_run.write_placeholders(REASON, folders=stale, files=[live / "metrics.json"])
    stage("supervise")(["--dataset", "sn", "--data", str(tiny_data("sn")), "--imported", str(tmp_path / "imported"),
                        "--out", str(m / "supervise_sn"), "--live", str(live), "--params", params])
    stage("freeze")(["--dataset", "sn", "--checkpoint", str(m / "supervise_sn"), "--out", str(m / "freeze_sn")])
    assert not list(tmp_path.rglob(not_run.MARKER))
    assert json.loads((live / "metrics.json").read_text())["step"] == 2
    assert (m / "freeze_sn" / "teacher.json").is_file() and not_run.reason(m / "supervise_sn", m / "freeze_sn") is None
