SHELL := /bin/bash
PYTHON ?= .venv/bin/python
LINT_PATHS = sb3_hmp/ tests/ scripts/
# Small networks on CPU: one thread is ~7x faster than two on a 2-core box (docs/performance.md).
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export MUJOCO_GL ?= egl
export PYTHONHASHSEED ?= 0

# Benchmark overrides (rl-zoo layout under logs/)
SEEDS ?= 0 1 2
STEPS ?=
JOBS ?= 1
TASKS ?=

.PHONY: install test pytest pytest-default-kernels test-cuda test-slow lint format check-codestyle type commit-checks clean train-demo \
	bench-update bench-step bench-envs soak benchmark-dmc benchmark-anymal benchmark-metaworld benchmark-fig3 benchmark-fig4 \
	benchmark-fig5 benchmark-fig7 benchmark-hoof benchmark-results benchmark-robustness benchmark-resume results-table manipulation-table \
	benchmark-robustness-anymal benchmark-robustness-finger benchmark-robustness-cartpole robustness-table plots

# torch is installed first, so the torch range in setup.cfg adds nothing. On this project's CI machines pip finds a
# local CPU wheel of 2.13.0; elsewhere plain PyPI gives a CUDA build of several GB, and
# TORCH_PIP_ARGS="--index-url https://download.pytorch.org/whl/cpu" asks for the CPU one.
TORCH_PIP_ARGS ?=
install:
	python3 -m venv .venv
	.venv/bin/pip install --upgrade pip
	.venv/bin/pip install "torch==2.13.0" $(TORCH_PIP_ARGS)
	.venv/bin/pip install -e ".[all,tests]"

# The default suite on TEST_WORKERS pytest-xdist workers, one core each (CI has 2 cores); TEST_WORKERS=0 runs it in
# one process. Each test module stays on one worker (tests/conftest.py); the slowest tests are listed at the end.
TEST_WORKERS ?= 2
pytest:
	$(PYTHON) -m pytest -x -q --timeout=900 -n $(TEST_WORKERS) --dist loadgroup --durations=15 tests/

test: install pytest

# The same suite on PyTorch's portable kernels (no AVX2/AVX-512), as another CPU would compute it (docs/reliability.md).
# Inductor's cache keys omit the capability: kernels cached by an AVX2 run fail to build here (torch 2.13), so this run
# keeps its own cache.
pytest-default-kernels:
	ATEN_CPU_CAPABILITY=default TORCHINDUCTOR_CACHE_DIR=$${TMPDIR:-/tmp}/torchinductor_default_kernels $(MAKE) pytest

# Only the tests that need a CUDA device (they skip without one).
test-cuda:
	$(PYTHON) -m pytest -q -m cuda tests/

test-slow:
	$(PYTHON) -m pytest -q -m slow tests/

lint:
	$(PYTHON) -m ruff check $(LINT_PATHS)

format:
	$(PYTHON) -m ruff check --select I --fix $(LINT_PATHS)
	$(PYTHON) -m ruff format $(LINT_PATHS)

check-codestyle:
	$(PYTHON) -m ruff check --select I $(LINT_PATHS)
	$(PYTHON) -m ruff format --check $(LINT_PATHS)

type:
	$(PYTHON) -m mypy sb3_hmp/

commit-checks: format type lint

train-demo:
	$(PYTHON) scripts/train_demo.py

bench-update:
	$(PYTHON) scripts/bench_update.py

# Wall-clock ms per env step of HMP NKCD and MPO beside SB3 SAC at their zoo entries, with the gradient step's FLOP
# floor (docs/performance.md); TASKS overrides the three tasks, BENCH_STEP_ARGS adds options (e.g. --device cuda).
bench-step:
	$(PYTHON) scripts/bench_step.py $(if $(TASKS),--tasks $(TASKS)) --hmp-variants compile:true --out logs/bench_step $(BENCH_STEP_ARGS)

bench-envs:
	$(PYTHON) scripts/bench_envs.py

soak:
	$(PYTHON) scripts/soak.py

# HMP (NKCD) vs HOOF_A2C, HOOF_TRPO, A2C and TRPO on Gymnasium MuJoCo v5 (docs/hoof.md); HMP_STEPS gives HMP its own budget.
benchmark-hoof:
	$(PYTHON) scripts/hoof_compare.py $(if $(TASKS),--tasks $(TASKS)) $(if $(SEEDS),--seeds $(SEEDS)) \
		$(if $(STEPS),--steps $(STEPS)) $(if $(HMP_STEPS),--hmp-steps $(HMP_STEPS)) --out logs/hoof_compare

clean:
	rm -rf .pytest_cache .mypy_cache .ruff_cache build dist *.egg-info
	find . -name __pycache__ -prune -exec rm -rf {} +

# >>> zoo benchmarks
# rl-zoo benchmark grids (docs/zoo.md). Overrides: TASKS (Gymnasium ids), SEEDS, STEPS (env steps per run; empty: each
# config's n_timesteps, the paper's budget), JOBS (runs at once, one core each), CHECKPOINT_FREQ (env steps between
# crash-safe checkpoints; `make benchmark-resume FOLDER=logs/<target>` continues the interrupted runs).
# Results: logs/<target>/<algo>/<env>_<id>/.
DMC_TASKS = sb3_hmp/dmc-cartpole-swingup-v0 sb3_hmp/dmc-cheetah-run-v0 sb3_hmp/dmc-finger-spin-v0 \
	sb3_hmp/dmc-quadruped-run-v0 sb3_hmp/dmc-humanoid-run-v0 sb3_hmp/dmc-reacher-hard-v0 sb3_hmp/dmc-walker-walk-v0
ANYMAL_TASKS = sb3_hmp/anymal-walk-v0 sb3_hmp/anymal-run-v0
# The manipulation study (docs/results.md, "Manipulation"): HMP at its zoo entry beside SB3's SAC, 100k env steps.
# Seed 0 first, then 1: `make benchmark-metaworld SEEDS=0`, then SEEDS=1; the hard case, door-open, at seed 0:
# `make benchmark-metaworld TASKS=sb3_hmp/metaworld-door-open-v3 SEEDS=0`. Success: info["success"] at any step.
METAWORLD_TASKS = sb3_hmp/metaworld-drawer-close-v3 sb3_hmp/metaworld-window-open-v3 sb3_hmp/metaworld-faucet-open-v3 \
	sb3_hmp/metaworld-button-press-topdown-v3
# The figure targets default to one quick task; the paper's panels: TASKS="$(DMC_TASKS) $(ANYMAL_TASKS)".
FIGURE_TASKS = sb3_hmp/dmc-cartpole-swingup-v0
EVAL_FREQ ?= 10000
EVAL_EPISODES ?= 10
BENCHMARK = $(PYTHON) scripts/run_benchmark.py --seeds $(SEEDS) --jobs $(JOBS) --eval-freq $(EVAL_FREQ) \
	--eval-episodes $(EVAL_EPISODES) $(if $(STEPS),--steps $(STEPS)) $(if $(CHECKPOINT_FREQ),--checkpoint-freq $(CHECKPOINT_FREQ))
BASELINE_ALGOS = hmp_nkcd hmp_rhpo hmp_mpo sac ddpg

benchmark-dmc:
	$(BENCHMARK) --algos $(BASELINE_ALGOS) --tasks $(or $(TASKS),$(DMC_TASKS)) -f logs/benchmark-dmc

benchmark-anymal:
	$(BENCHMARK) --algos $(BASELINE_ALGOS) --tasks $(or $(TASKS),$(ANYMAL_TASKS)) -f logs/benchmark-anymal

benchmark-metaworld:
	$(BENCHMARK) --steps $(or $(STEPS),100000) --algos hmp sac --tasks $(or $(TASKS),$(METAWORLD_TASKS)) \
		-f logs/benchmark-metaworld

# docs/results.md, "Manipulation": copies the study's small files to docs/results/manipulation/ and redraws its table
# and success-rate curves from them.
manipulation-table:
	$(PYTHON) scripts/manipulation_table.py $(if $(wildcard logs/benchmark-metaworld),-f logs/benchmark-metaworld)

# docs/results.md: SB3 SAC (zoo_configs/sac.yml) beside HMP's MPO, NC2 and NKCD presets at 100k env steps (STEPS), an
# evaluation every 10k; then `make results-table` copies the runs' small files to docs/results/ and redraws the table.
RESULTS_TASKS = sb3_hmp/dmc-cartpole-swingup-v0 sb3_hmp/dmc-finger-spin-v0
RESULTS_ALGOS = sac hmp_mpo hmp_nc2 hmp_nkcd
benchmark-results:
	$(BENCHMARK) --steps $(or $(STEPS),100000) --algos $(RESULTS_ALGOS) --tasks $(or $(TASKS),$(RESULTS_TASKS)) \
		-f logs/results-dmc

benchmark-resume:
	@test -n "$(FOLDER)" || { echo "make benchmark-resume: set FOLDER, e.g. FOLDER=logs/results-dmc"; exit 1; }
	$(PYTHON) scripts/run_benchmark.py --resume --jobs $(JOBS) -f $(FOLDER)

results-table:
	$(PYTHON) scripts/results_table.py $(if $(wildcard logs/results-dmc),-f logs/results-dmc)
	$(PYTHON) scripts/results_summary.py

# Figure 3: N(sigma 0.3) + C2 and N(sigma 0.3) + C9 against their single components.
benchmark-fig3:
	$(BENCHMARK) --algos hmp_nc2 hmp_nc9 hmp_n0.3 hmp_c2 hmp_c9 --tasks $(or $(TASKS),$(FIGURE_TASKS)) -f logs/fig3

# Figure 4: NKCD against N, K, C and D alone, and against RHPO and DDPG.
benchmark-fig4:
	$(BENCHMARK) --algos hmp_nkcd hmp_n hmp_k hmp_c hmp_d hmp_rhpo ddpg --tasks $(or $(TASKS),$(FIGURE_TASKS)) -f logs/fig4

# Figure 5: random:10 HMPs, one random instance per seed (the paper: 10, SEEDS="0 1 2 3 4 5 6 7 8 9"), beside RHPO.
benchmark-fig5:
	$(BENCHMARK) --algos hmp_random10 hmp_rhpo --tasks $(or $(TASKS),$(FIGURE_TASKS)) -f logs/fig5

# Figure 7: sigma_ini, architecture, activation and learning-rate variations, single and as diverse mixtures; the
# standard value of every row is hmp_mpo and the homogeneous mixture is hmp_rhpo.
FIG7_ALGOS = hmp_mpo hmp_rhpo hmp_std0.3 hmp_std3.0 hmp_std_mix hmp_arch20 hmp_arch200x200 hmp_arch_mix \
	hmp_leaky_relu hmp_tanh hmp_act_mix hmp_lr2e-5 hmp_lr2e-3 hmp_lr_mix
benchmark-fig7:
	$(BENCHMARK) --algos $(FIG7_ALGOS) --tasks $(or $(TASKS),$(FIGURE_TASKS)) -f logs/fig7

# The paper's robustness claim (issue 24; docs/results.md, "Robustness"): Figure 3's narrow Gaussian, bang-bang head
# and their mixture, and Figure 7's sigma_ini row (std0.3 is n0.3, std1.0 is mpo), beside SAC on anymal-walk, at
# 100k env steps with crash-safe checkpoints (ROBUSTNESS_SEEDS, default 0). The target is re-runnable (--continue): run
# it again to grow the grid, which skips the finished runs, resumes the interrupted ones from their newest checkpoint
# and starts the rest. ANYmal first: it is the paper's headline domain.
ROBUSTNESS_SEEDS ?= 0
ROBUSTNESS = $(PYTHON) scripts/run_benchmark.py --seeds $(ROBUSTNESS_SEEDS) --jobs $(JOBS) --eval-freq $(EVAL_FREQ) \
	--eval-episodes $(EVAL_EPISODES) --steps $(or $(STEPS),100000) --checkpoint-freq $(or $(CHECKPOINT_FREQ),10000) \
	--continue -f logs/robustness
# One task's grid alone: benchmark-robustness-anymal, -finger or -cartpole (a task's table is complete once its runs
# are, so a sitting too short for the whole grid can finish one task).
benchmark-robustness: benchmark-robustness-anymal benchmark-robustness-finger benchmark-robustness-cartpole
benchmark-robustness-anymal:
	$(ROBUSTNESS) --algos hmp_nc2 sac hmp_n0.3 hmp_c2 hmp_mpo hmp_std3.0 hmp_std_mix --tasks sb3_hmp/anymal-walk-v0
benchmark-robustness-finger:
	$(ROBUSTNESS) --algos hmp_nc2 hmp_n0.3 hmp_c2 hmp_std3.0 hmp_std_mix --tasks sb3_hmp/dmc-finger-spin-v0
benchmark-robustness-cartpole:
	$(ROBUSTNESS) --algos hmp_nc2 hmp_n0.3 hmp_c2 --tasks sb3_hmp/dmc-cartpole-swingup-v0
# The grid's tables in docs/results.md ("Robustness") and its small files in docs/results/robustness/ (without -f, the
# script redraws the tables from those files alone), with the earlier runs of docs/results/ that are cells of the grid
# (its learners and protocol at today's zoo cadence, e.g. the DMC runs of NC2, MPO and SAC), and the learning curves
# of every row of those tables, earlier cells included, in docs/results/robustness/plots/learning_curves.png.
robustness-table:
	$(PYTHON) scripts/robustness_table.py -f logs/robustness --earlier docs/results \
	--plot docs/results/robustness/plots/learning_curves.png

# Plots and tables of every benchmark folder present (or PLOT_FOLDERS="logs/fig3 ..."), into <folder>/plots/.
PLOT_FOLDERS ?= $(wildcard logs/benchmark-dmc logs/benchmark-anymal logs/benchmark-metaworld logs/fig3 logs/fig4 \
	logs/fig5 logs/fig7)
plots:
	@test -n "$(strip $(PLOT_FOLDERS))" || { echo "make plots: no benchmark logs yet; run a benchmark-* target first."; exit 1; }
	for folder in $(PLOT_FOLDERS); do $(PYTHON) scripts/plot_results.py -f $$folder -o $$folder/plots || exit 1; done
# <<< zoo benchmarks
