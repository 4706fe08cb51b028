# TD3 hyperparameters for ridegym, rl-baselines3-zoo style (see ppo.yml for the format).
# noise_type / noise_std: the exploration noise added to the action (the zoo's keys).
#
# Why these values: the zoo's TD3 defaults for continuous control (gaussian noise 0.1, policy
# delay 2, target noise 0.2 clipped at 0.5) with the horizon and update ratio of sac.yml.

ridegym/SpeedBumps-v1:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  normalize: false
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  learning_rate: !!float 1e-3
  train_freq: 8
  gradient_steps: 8
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: normal
  noise_std: 0.1
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

ridegym/SpeedBumps-v0:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  env_kwargs: {time_weight: 3.0}  # reward only (see ppo.yml)
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  learning_rate: !!float 1e-3
  train_freq: 8
  gradient_steps: 8
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: normal
  noise_std: 0.1
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

# SemiActive-v0: as sac.yml's entry (scaled observations, gamma 0.99: 1 s at 10 ms control).
ridegym/SemiActive-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  normalize: false
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  learning_rate: !!float 1e-3
  train_freq: 8
  gradient_steps: 8
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: normal
  noise_std: 0.1
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu
