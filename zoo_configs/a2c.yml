# Baseline A2C of the HOOF comparison (OpenAI Baselines a2c defaults, as in Paul et al. 2019), on Gymnasium MuJoCo v5.
# Differences from SB3's A2C defaults: 40 envs (batch 200), ent_coef 0.01, lr 7e-4 decaying linearly to 0,
# TF-style RMSProp (eps inside the square root). See docs/hoof.md.
HalfCheetah-v5: &a2c-hoof-baseline
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_envs: 40
  n_steps: 5
  learning_rate: lin_7e-4
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  gamma: 0.99
  gae_lambda: 1.0
  policy_kwargs: "dict(optimizer_class=RMSpropTFLike, optimizer_kwargs=dict(alpha=0.99, eps=1e-5, weight_decay=0))"

Hopper-v5: *a2c-hoof-baseline
Walker2d-v5: *a2c-hoof-baseline
Ant-v5: *a2c-hoof-baseline
