# HOOF-A2C (Paul et al. 2019, learning rate searched, eps = 0.03) on Gymnasium MuJoCo v5.
# Same base settings as zoo_configs/a2c.yml; HOOF_A2C already defaults to TF-style RMSProp and ent_coef 0.01.
# Run with: python -m sb3_hmp.train --algo hoof_a2c --env HalfCheetah-v5 -conf zoo_configs/hoof_a2c.yml
HalfCheetah-v5: &hoof-a2c
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_envs: 40
  n_steps: 5
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  gamma: 0.99
  gae_lambda: 1.0
  lr_upper_bound: 0.01
  n_lr_candidates: 100
  max_kl: 0.03

Hopper-v5: *hoof-a2c
Walker2d-v5: *hoof-a2c
Ant-v5: *hoof-a2c
