# HMP (sb3_hmp.HMP) in rl-zoo3 syntax. Run with:
#   python -m sb3_hmp.train --algo hmp --env <id> -conf zoo_configs/hmp.yml --gym-packages sb3_hmp.envs -f logs
# Every hyperparameter and its source is in the HMP class docstring. The paper's standard policy (section 5.3) is
# pi_l = [200], ELU, learning rate 2e-4, sigma_ini = 1.0; its studies are the variants in zoo_configs/hmp_variants.yml
# (--algo hmp_<variant>), applied on top of the entries below. Default components: NKCD (Figure 4).

# DeepMind Control Suite (state observations, 1000-step episodes, no action repeat).
sb3_hmp/dmc-cartpole-swingup-v0: &dmc
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 2e-4
  learning_starts: 1000
  # Two gradient steps per env step, measured on cartpole-swingup (this 2-core box, docs/results.md "Cadence"): NC2 at
  # 30k env steps 675/685/307 (seeds 0-2) against 244/157/480 with one step per env step, and 368/383 with two steps of
  # half the batch; a step every 8 env steps left NC2/NKCD/MPO at 196/145/147 after 100k. About 1.7x the compute of
  # one step per env step.
  train_freq: 1
  gradient_steps: 2
  batch_size: 32
  sequence_length: 10
  n_action_samples: 20
  squash_steps: 2
  target_update_interval: 100
  retrace_lambda: 0.95
  epsilon: 0.1
  policy_kwargs: "dict(components='NKCD', critic_net_arch=[256, 256])"

sb3_hmp/dmc-cheetah-run-v0: *dmc
sb3_hmp/dmc-finger-spin-v0: *dmc
sb3_hmp/dmc-reacher-hard-v0: *dmc
sb3_hmp/dmc-walker-walk-v0: *dmc
sb3_hmp/dmc-walker-run-v0: *dmc
sb3_hmp/dmc-quadruped-run-v0:
  <<: *dmc
  n_timesteps: !!float 2e6
sb3_hmp/dmc-humanoid-run-v0:
  <<: *dmc
  n_timesteps: !!float 5e6

# ANYmal C walk and run (PD position targets, 1000-step episodes).
sb3_hmp/anymal-run-v0: &anymal
  <<: *dmc
  n_timesteps: !!float 2e6
# Walk: one narrow Gaussian (N0.3), measured at 100k env steps, seed 0 (docs/results.md, "Robustness"): five of five
# deterministic episodes last 1000 steps at 1.07-1.14 m/s, return 94.8 against SAC's 31.6; NC2 falls in 4 of 5
# (-5.5). NKCD and the sigma mixture have not been run on ANYmal; run keeps the Control Suite's NKCD, unmeasured.
sb3_hmp/anymal-walk-v0:
  <<: *anymal
  policy_kwargs: "dict(components='N0.3', critic_net_arch=[256, 256])"

# Metaworld v3 (MT1, random goals, 500-step episodes); is_success (success at any step) goes to the monitor files.
# The Control Suite entry, measured on drawer-close at 20k env steps, seed 0 (docs/results.md, "Manipulation",
# docs/results/manipulation/diagnosis/hmp/): deterministic success 1.0 from 10k on, SAC 0.0-0.2. The 100k study of
# `make benchmark-metaworld` is still to run; no setting here is tuned for Metaworld.
sb3_hmp/metaworld-reach-v3: &metaworld
  <<: *dmc
  monitor_kwargs: "dict(info_keywords=('is_success',))"
sb3_hmp/metaworld-push-v3: *metaworld
sb3_hmp/metaworld-pick-place-v3: *metaworld
sb3_hmp/metaworld-door-open-v3: *metaworld
sb3_hmp/metaworld-drawer-open-v3: *metaworld
sb3_hmp/metaworld-button-press-topdown-v3: *metaworld
sb3_hmp/metaworld-window-open-v3: *metaworld
sb3_hmp/metaworld-drawer-close-v3: *metaworld
sb3_hmp/metaworld-faucet-open-v3: *metaworld

# Gymnasium MuJoCo v5 (Figure 6's HOOF comparison tasks).
HalfCheetah-v5: &mujoco
  <<: *dmc
Hopper-v5: *mujoco
Walker2d-v5: *mujoco
Ant-v5: *mujoco

# Pendulum-v1: solves (>= -250) in about 6000 steps on a CPU.
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  # The 6000-step solve above is measured with one gradient step per env step.
  gradient_steps: 1
  learning_starts: 1000
  target_update_interval: 25
  policy_kwargs: "dict(components='NC2', critic_net_arch=[64, 64])"
