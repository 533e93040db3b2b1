# Baseline TRPO of the HOOF comparison (OpenAI Baselines trpo_mpi mujoco defaults, batch 10 000), on Gymnasium MuJoCo v5.
# sb3-contrib averages the KL over action dimensions while Baselines sums it, so Baselines' max_kl 0.01 becomes
# target_kl = 0.01 / action_dim (HalfCheetah and Walker2d 6, Hopper 3, Ant 8). See docs/hoof.md.
HalfCheetah-v5: &trpo-hoof-baseline
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_envs: 1
  n_steps: 10000
  batch_size: 80
  gamma: 0.99
  gae_lambda: 0.98
  cg_max_steps: 10
  cg_damping: 0.1
  n_critic_updates: 5
  learning_rate: !!float 1e-3
  sub_sampling_factor: 5
  target_kl: 0.0016667
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"

Hopper-v5:
  <<: *trpo-hoof-baseline
  target_kl: 0.0033333

Walker2d-v5: *trpo-hoof-baseline

Ant-v5:
  <<: *trpo-hoof-baseline
  target_kl: 0.00125
