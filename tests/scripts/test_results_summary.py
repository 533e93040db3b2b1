"""scripts/results_summary.py: the summary of docs/results.md and the README's glance, from the committed runs."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.script_module import load_script

results_summary = load_script("results_summary")
REPO = Path(__file__).resolve().parents[2]
CARTPOLE = "sb3_hmp/dmc-cartpole-swingup-v0"


def test_the_committed_summary_and_glance_are_what_the_committed_runs_give():
    # The documents' summaries are generated: editing a run's files, or the documents by hand, fails this test until
    # `make results-table` is run again.
    arguments = ["--results", str(REPO / "docs/results"), str(REPO / "docs/results/robustness")]
    arguments += ["--doc", str(REPO / "docs/results.md"), "--readme", str(REPO / "README.md"), "--check"]
    assert results_summary.main(arguments) == 0


def _run(folder: Path, algo: str, seed: int, returns: list[float], gradient_steps: int = 2, monitor: str = "") -> None:
    run = folder / algo / f"{CARTPOLE.replace('/', '-')}_{seed + 1}"
    (run / "env").mkdir(parents=True)
    (run / "env" / "args.yml").write_text(yaml.safe_dump({"env": CARTPOLE, "seed": seed}))
    (run / "env" / "config.yml").write_text(yaml.safe_dump({"gradient_steps": gradient_steps, "n_action_samples": 20}))
    (run / "0.monitor.csv").write_text(monitor or f"#{algo}{seed}{gradient_steps}\n")
    timesteps = 10_000 * np.arange(1, len(returns) + 1)
    np.savez(run / "evaluations.npz", timesteps=timesteps, results=np.repeat(np.array(returns)[:, None], 10, axis=1))


@pytest.fixture
def documents(tmp_path):
    doc, readme = tmp_path / "results.md", tmp_path / "README.md"
    doc.write_text("# R\n<!-- summary-table -->\n<!-- /summary-table -->\nrest\n")
    readme.write_text("# P\n<!-- results-at-a-glance -->\nstale\n<!-- /results-at-a-glance -->\n")
    return doc, readme


def test_only_finished_runs_at_the_current_settings_count_and_each_once(tmp_path, documents):
    doc, readme = documents
    results = tmp_path / "results"
    _run(results, "sac", 0, [100.0 * step for step in range(1, 11)])  # final 1000: the threshold is 900
    _run(results, "hmp_nkcd", 0, [0, 0, 0, 950, 950, 950, 950, 950, 950, 800])  # reaches 900 at 40k
    _run(results, "hmp_nkcd", 1, [0] * 9 + [500])  # never reaches it
    _run(results, "hmp_mpo", 0, [0] * 10, gradient_steps=1)  # the former cadence: left out
    _run(results, "hmp_nc2", 0, [900.0] * 5)  # unfinished: left out
    copy = tmp_path / "copy"
    shutil.copytree(results / "sac", copy / "sac")  # the same SAC run in a second folder counts once
    arguments = ["--results", str(results), str(copy), "--doc", str(doc), "--readme", str(readme)]
    assert results_summary.main(arguments) == 0
    text = doc.read_text()
    assert "| cartpole-swingup | SAC | 0 | 1000.0 (1000.0) | 90k |" in text
    assert "| cartpole-swingup | NKCD | 0, 1 | 650.0 (800.0, 500.0) | 40k, not reached |" in text
    assert "| cartpole-swingup | MPO | none yet | | |" in text and "| cartpole-swingup | NC2 | none yet | | |" in text
    assert "- **cartpole-swingup**, mean final return at 100k env steps: SAC 1000 (1 seed), NKCD 650 (2 seeds)." in (
        readme.read_text()
    )
    assert "stale" not in readme.read_text() and text.endswith("<!-- /summary-table -->\nrest\n")
    assert results_summary.main([*arguments, "--check"]) == 0
    doc.write_text(text.replace("650.0", "651.0"))
    assert results_summary.main([*arguments, "--check"]) == 1
