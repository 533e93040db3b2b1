!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 256
  - - buffer_size
    - 1000000
  - - callback
    - - sb3_hmp.common.checkpoints.CrashSafeCheckpoint:
          save_freq: 10000
          save_path: logs/robustness/checkpoints/sac_sb3_hmp-anymal-walk-v0_seed1
  - - ent_coef
    - auto
  - - gamma
    - 0.99
  - - gradient_steps
    - 1
  - - learning_rate
    - 0.0003
  - - learning_starts
    - 5000
  - - n_timesteps
    - 2000000.0
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(net_arch=[256, 256])
  - - tau
    - 0.005
  - - train_freq
    - 1
