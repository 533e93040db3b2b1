!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 32
  - - callback
    - - sb3_hmp.common.checkpoints.CrashSafeCheckpoint:
          save_freq: 10000
          save_path: logs/robustness/checkpoints/hmp_std3.0_sb3_hmp-anymal-walk-v0_seed0
  - - epsilon
    - 0.1
  - - gradient_steps
    - 2
  - - learning_rate
    - 0.0002
  - - learning_starts
    - 1000
  - - n_action_samples
    - 20
  - - n_timesteps
    - 2000000.0
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - components:
      - init_std: 3.0
        type: gaussian
      critic_net_arch:
      - 256
      - 256
  - - retrace_lambda
    - 0.95
  - - sequence_length
    - 10
  - - squash_steps
    - 2
  - - target_update_interval
    - 100
  - - train_freq
    - 1
