# SAC hyperparameters for ridegym, rl-baselines3-zoo style (see ppo.yml for the format).
#
# Why these values: the zoo's continuous-control defaults (buffer 1e6, batch 256, tau 0.005,
# automatic entropy) with a shorter horizon (gamma 0.98, episodes of ~70 steps) and a learning
# start of 2000 steps (~30 episodes of random driving). train_freq 8 with 8 envs and
# gradient_steps 8 keeps one gradient step per env step, the zoo's ratio, while stepping the
# vector env in blocks.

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
  learning_rate: !!float 3e-4
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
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
  learning_rate: !!float 3e-4
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

# SemiActive-v0 (issue 11: damping commands per corner, 10 ms control, 200 m of ISO 8608 class C
# at 45 km/h, a new road each episode): the observations are scaled to order one by the env,
# so no normalisation; gamma 0.99 is a 1 s horizon at 10 ms, the period of the body's heave
# and pitch modes (1-1.5 Hz), which is how far a damping command's effect reaches; the zoo's
# other defaults as above. Episodes are 1600 steps, so learning_starts 2000 is about one
# episode per env of random damping.
# Reward scale and entropy (measured 2026-12-22, seed 0, 360 s): with the env's a_ref of
# 1 m/s^2 a step's reward is about -0.002 and the entropy coefficient starts at SB3's 1.0, so
# the whole run went into decaying it (0.0013 after 23k updates) and the policy stayed
# near-random (held-out Wk RMS 0.85 m/s^2, tuned passive 0.38). Hence a_ref = 0.1 m/s^2
# (rewards of order 0.1-1 a step; the Wk RMS it is judged on does not change) and an initial
# entropy coefficient of 0.01.
# This entry does not beat the tuned damping laws (held-out 0.58-0.59 against groundhook's
# 0.395); ppo.yml's does (0.389, 5 seeds). Why SAC falls short here (2026-12-25, 30k steps: a
# critic far from its fixed point and a policy that switches hard across states) is in
# env-core/docs/semi-active.md, "PPO that stays soft".
ridegym/SemiActive-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  normalize: false
  env_kwargs: {comfort_scale_m_per_s2: 0.1}
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  learning_rate: !!float 3e-4
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto_0.01
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu
