import base64
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd

from selfmodel.report import make_report
from selfmodel.report.__main__ import main
from tests.report.fake_sweep import ffksm_metrics, paper_sweep, write_job

ROOT = Path(__file__).resolve().parents[2]


def embedded_pngs(text: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)]


def test_report_files_and_contents(tmp_path):
    sweep = paper_sweep(tmp_path)
    page = make_report(sweep)
    out = sweep / "report"
    assert page == out / "report.html"
    names = ["baselines", "denoise_bars", "level_sp", "mask_mse_sp", "segmentation", "tasks"]
    assert sorted(p.name for p in (out / "figures").iterdir()) == [f"{n}.png" for n in names]
    text = page.read_text()
    pngs = embedded_pngs(text)
    assert len(pngs) == len(names) and all(p.startswith(b"\x89PNG") for p in pngs)
    assert set(pngs) == {(out / "figures" / f"{n}.png").read_bytes() for n in names}
    assert not re.search(r'src="(?!data:)', text)  # self-contained: nothing loaded from elsewhere
    for expected in ("<td>1.125</td>", "<td>0.0054</td>", "<td>4</td>", "CUDA out of memory", "Table I",
                     "Claims at 95 %", "no interval", "Seeds per cell: <b>1</b>",
                     "background: photos", "<td>0.69</td>", "trajectory_error_m", "<td>0.015</td>",
                     "5 ok", "1 failed",
                     "mask MSE / clean-image mask MSE by pipeline"):
        assert expected in text, expected
    results = pd.read_csv(out / "results.csv")
    assert len(results) == 6 and results["status"].value_counts().to_dict() == {"ok": 5, "failed": 1}
    summary = pd.read_csv(out / "summary.csv")
    assert summary["vs_clean"].round(3).tolist() == [1.0, 4.0, 1.0, 1.125]
    # Re-running the report on the sweep (its own report folder now inside) gives the same jobs.
    make_report(sweep)
    assert len(pd.read_csv(out / "results.csv")) == 6


def test_rerun_drops_figures_whose_data_is_gone(tmp_path):
    sweep = tmp_path / "s"
    write_job(sweep / "0", noise="sp", level=0.1, metrics=ffksm_metrics(0.02))
    make_report(sweep, tmp_path / "out")
    assert (tmp_path / "out" / "figures" / "mask_mse_sp.png").is_file()
    (sweep / "0" / "metrics.json").unlink()
    text = make_report(sweep, tmp_path / "out").read_text()
    assert not (tmp_path / "out" / "figures" / "mask_mse_sp.png").exists()
    assert "1 missing" in text and embedded_pngs(text) == []


def test_cli_prints_the_table_and_where_the_report_is(tmp_path, capsys):
    sweep = paper_sweep(tmp_path)
    assert main([f"sweep_dir={sweep}", f"out_dir={tmp_path / 'out'}"]) == 0
    printed = capsys.readouterr().out
    assert "6 jobs: 5 ok, 1 failed, 0 missing" in printed
    assert "CUDA out of memory" in printed and "1.125" in printed and "ours" in printed
    assert f"report: {tmp_path / 'out' / 'report.html'}" in printed
    assert (tmp_path / "out" / "report.html").is_file()


def test_cli_refuses_bad_directories_with_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for bad in (tmp_path / "nowhere", tmp_path / "empty", ROOT / "conf"):
        assert main([f"sweep_dir={bad}"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: ") and str(bad) in err
    assert not (tmp_path / "empty" / "report").exists()
    assert main([]) == 2
    assert "Missing mandatory value: sweep_dir" in capsys.readouterr().err
    assert main([str(tmp_path)]) == 2  # a bare path is not an override: one line saying so
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "arguments are key=value overrides" in err


def test_module_entry_point_exit_code(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "selfmodel.report", f"sweep_dir={tmp_path / 'nowhere'}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: sweep directory not found: {tmp_path / 'nowhere'}; expected a Hydra sweep folder from "
        "`python train.py -m ...` (job folders with config_resolved.yaml or .hydra/)"
    ]
