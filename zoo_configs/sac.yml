# SB3 SAC baseline on the tasks of zoo_configs/hmp.yml (SB3 defaults: 256x256 ReLU, lr 3e-4, batch 256, tau 0.005,
# automatic entropy). 5000 random steps first, as in pytorch_sac (the DMC SAC reference of docs/zoo.md).
# Run with: python -m sb3_hmp.train --algo sac --env <id> -conf zoo_configs/sac.yml --gym-packages sb3_hmp.envs
sb3_hmp/dmc-cartpole-swingup-v0: &dmc
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"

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

sb3_hmp/anymal-walk-v0: &anymal
  <<: *dmc
  n_timesteps: !!float 2e6
sb3_hmp/anymal-run-v0: *anymal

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

HalfCheetah-v5: &mujoco
  <<: *dmc
  learning_starts: 10000
Hopper-v5: *mujoco
Walker2d-v5: *mujoco
Ant-v5: *mujoco

# rl-zoo3's own tuned Pendulum entry.
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
