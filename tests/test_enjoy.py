"""``python -m sb3_hmp.enjoy`` on an HMP agent trained through rl-zoo."""

from tests.zoo_runs import TASK, run_python, variants_file, zoo_logs  # noqa: F401


def test_enjoy_runs_a_trained_hmp_agent(zoo_logs, variants_file):  # noqa: F811
    result = run_python(
        [
            *("-m", "sb3_hmp.enjoy", "--algo", "hmp_tiny", "--env", TASK, "--gym-packages", "sb3_hmp.envs"),
            *("-f", str(zoo_logs), "--exp-id", "2", "-n", "210", "--no-render", "--deterministic", "--seed", "0"),
        ],
        variants_file,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"Loading {zoo_logs}/hmp_tiny/{TASK}_2/{TASK}.zip" in result.stdout
    # Pendulum episodes last 200 steps: 210 steps finish one and report its return.
    assert "Episode Reward:" in result.stdout
