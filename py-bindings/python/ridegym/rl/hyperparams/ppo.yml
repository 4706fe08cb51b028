# PPO hyperparameters for ridegym, rl-baselines3-zoo style: one entry per env id, each a
# mapping of stable-baselines3 PPO arguments plus the zoo's n_envs, n_timesteps, policy,
# normalize, policy_kwargs and env_kwargs (env settings). Schedules: "lin_<x>" decays x
# linearly to 0 over the run. `ridegym-rl train --hparams FILE` takes a file of this form (or a
# flat mapping for one env); `--hp key=value` overrides one key.
#
# Why these values: an episode of the default road is ~70-100 control steps (0.1 s each); 8
# envs x 256 steps (2048 samples, ~25 episodes) per update. A small MLP
# (64x64, tanh) is enough for 12 order-one inputs and stays small enough to ship. log_std_init
# -1 (std 0.37) explores without banging the action at +-1 every step, which would shake the
# body and teach only noise.

# v1, measured on the env's v1 branch (seed 0, 8 envs): with gamma 0.98 the policy drifted
# slower and slower (traverse 6.6 s -> 15.9 s, return -3.54 -> -4.12 over 22k steps): the time
# cost is paid every step to the end of the episode (~100 steps), which gamma 0.98 discounts
# away, while a smaller peak is paid at once. With gamma 0.999 (horizon ~1000 steps, the whole
# episode) and gae_lambda 0.98 the return fell more slowly (-3.537 -> -3.552 over 10k steps,
# against -3.598 with 0.98 at 10k); still a drift, so these values are not validated yet.
ridegym/SpeedBumps-v1:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 1.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0
# Measured since (5 seeds x 100k env steps each, both settings): with gamma 0.999 /
# gae_lambda 0.98 every seed drifted to 15.6-20.7 s on the paper's road at 25 km/h (constant
# speed: 6.55 s), 25-47 % worse than the constant-speed curve at that time (session of
# 2026-12-18); with gamma 1 / gae_lambda 1, the undiscounted return the env's reward
# telescopes into, the five seeds stayed at 7-10 s and -2.3 % [-3.1, -1.4] (2026-12-15, the
# shipped pretrained policy is seed 0 of that run). So the undiscounted values are the default.

# v0 has an asymmetric action map (-1 = -4, +1 = +2 m/s^2) and an absorbing standstill (issue
# 9): with the defaults PPO drifts into braking and waits out the clock (measured: finished
# fraction 1.0 -> 0.25 within 12k steps). Two changes that leave the dynamics and observations
# of gymnasium.make(v0) as they are, so the policy runs on the default env: the time weight 3
# (reward only: standing 60 s costs -180 against ~-45 for driving through), and a smaller
# initial exploration (std 0.22), whose braking bias (mean a_cmd of a clipped zero-mean
# Gaussian through the asymmetric map) is smaller.
ridegym/SpeedBumps-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  env_kwargs: {time_weight: 3.0}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.5

# SemiActive-v0 (issue 11): scaled observations, so no normalisation of them; the reward is a
# per-step Wk-weighted mean square (dense, ~0.01 per step), normalised by its running scale;
# gamma 0.99 / GAE 0.95: a 1 s horizon at 10 ms control, the body modes' period; 2048 steps
# per update (8 x 256) is about 1.3 episodes of 1600 steps.
ridegym/SemiActive-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  normalize: {norm_obs: false, norm_reward: true}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0
