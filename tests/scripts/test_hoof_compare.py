"""scripts/hoof_compare.py --plot-only: redraws the table and figure from every stored record, whatever its budget."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _record(algorithm: str, steps: int, wall_seconds: float, update_ms: float) -> dict:
    return {
        "algorithm": algorithm,
        "task": "HalfCheetah-v5",
        "seed": 0,
        "steps": steps,
        "wall_seconds": wall_seconds,
        "n_updates": 10,
        "mean_update_ms": update_ms,
        "final_train_return": 12.0,
        "eval_return": 34.0,
        "eval_return_std": 1.0,
        "episodes": [[1000, 5.0], [2000, 12.0]],
        "hyperparameters": [],
    }


def _plot_only(out: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, "scripts/hoof_compare.py", "--tasks", "HalfCheetah-v5", "--steps", "5000"]
    return subprocess.run([*command, "--plot-only", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_plot_only_keeps_records_of_other_budgets_and_pairs_hoof_with_its_base(tmp_path):
    records = [_record("hmp", 200_000, 4451.0, 148.8), _record("hoof_a2c", 2000, 134.0, 97.3), _record("a2c", 2000, 39.0, 5.2)]
    (tmp_path / "results.json").write_text(json.dumps(records))
    result = _plot_only(tmp_path)
    assert result.returncode == 0, result.stderr
    table = (tmp_path / "table.md").read_text()
    assert "| HalfCheetah-v5 | HMP (NKCD) | 200000 | 1 |" in table and "| 4451 | 148.8 |" in table
    assert "| HalfCheetah-v5 | 0 | HOOF-A2C | 97.30 | A2C | 5.20 | 18.7x |" in table
    assert (tmp_path / "figure6.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "results.json").read_text()) == records  # redrawing writes no results


def test_plot_only_without_results_names_the_missing_file(tmp_path):
    result = _plot_only(tmp_path)
    assert result.returncode != 0
    assert f"--plot-only: no {tmp_path / 'results.json'}; run the comparison first" in result.stderr
