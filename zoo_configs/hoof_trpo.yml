# HOOF-TNPG (Paul et al. 2019: delta, gamma and lambda searched) on Gymnasium MuJoCo v5; same base as zoo_configs/trpo.yml.
# The paper draws 50 (gamma, lambda) pairs x 50 step sizes (2 500 policy evaluations of the 10 000-step batch per
# update); 20 x 20 keeps an update at a few seconds on a 2-core CPU. Set both counts to 50 for the paper's search.
HalfCheetah-v5: &hoof-trpo
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_envs: 1
  n_steps: 10000
  batch_size: 80
  cg_max_steps: 10
  cg_damping: 0.1
  n_critic_updates: 5
  learning_rate: !!float 1e-3
  sub_sampling_factor: 5
  gamma_range: [0.85, 1.0]
  lambda_range: [0.85, 1.0]
  target_kl_range: [0.001, 0.1]
  n_gamma_lambda_candidates: 20
  n_target_kl_candidates: 20
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"

Hopper-v5: *hoof-trpo
Walker2d-v5: *hoof-trpo
Ant-v5: *hoof-trpo
