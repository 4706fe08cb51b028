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
# per-step Wk-weighted mean square (dense, ~0.01 per step), normalised by its running scale.
# Measured 2026-12-25 (env-core/docs/semi-active.md, "PPO that stays soft"), one seed, held-out
# roads: the comfort optimum is the softest rear damper (c_min; the log map's a = -1: a rear
# at a = -0.83 costs 10 % of Wk RMS) and a front near a = -0.67, from a start at a = 0 (Wk RMS
# 1.1 m/s^2, three times the optimum), so what limits the learner is how fast its mean walks
# to the bound. Hence:
# - damper_action = "axle" (2 components: the vehicle is symmetric, so its best constant
#   damping is the same left and right, and half the dimension halves the search) and
#   damper_command_map = "log"
#   (the front optimum at a = -0.67 instead of the linear map's -0.91, off the bound);
# - n_steps 64 (512 samples per update, 4 x the updates per env step of 8 x 256: the mean
#   moves a bounded step per update, and 8 x 256 had the rear only at a = -0.55 after 61k
#   steps), n_epochs 5 (the learner's share stays ~0.4 of the wall time);
# - log_std_init -1.5 (std 0.22): the Gaussian's actions are clipped to [-1, 1], so with a
#   wide std (-0.5: 0.6) the noisy optimum of the mean lies far past the bound (clipped
#   samples all cost the same, samples inside cost more) and both axles went to c_min
#   (0.390); std 0.22 keeps the front interior for a while;
# - gamma 0.98 / GAE 0.95: a 0.5 s horizon, half a body-mode period; gamma 0.9 (0.1 s)
#   learned as fast and ended the same (0.388 at 77k steps).
# The front's optimum is weak (c_min front costs 1.2 % of Wk RMS on the training roads), and
# after ~100k steps the front drifts to c_min too; the budget is 150k steps (4-5 min a seed).
ridegym/SemiActive-v0:
  n_envs: 8
  n_timesteps: !!float 1.5e5
  policy: MlpPolicy
  normalize: {norm_obs: false, norm_reward: true}
  env_kwargs: {damper_action: axle, damper_command_map: log}
  n_steps: 64
  batch_size: 256
  n_epochs: 5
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
