# SB3 DDPG (Figure 4's DDPG baseline) on the tasks of zoo_configs/hmp.yml: rl-zoo3's MuJoCo settings (400x300 ReLU, lr 1e-3, batch 256, Gaussian
# action noise 0.1), with 5000 random steps first as for SAC.
# Run with: python -m sb3_hmp.train --algo ddpg --env <id> -conf zoo_configs/ddpg.yml --gym-packages sb3_hmp.envs
sb3_hmp/dmc-cartpole-swingup-v0: &dmc
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[400, 300])"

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
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  gradient_steps: 1
  train_freq: 1
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[400, 300])"
