!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 32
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
      - init_std: 0.3
        type: gaussian
      - init_std: 1.0
        type: gaussian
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
