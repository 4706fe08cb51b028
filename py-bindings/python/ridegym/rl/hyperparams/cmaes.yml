# CMA-ES over an MLP policy (ridegym.rl.es), rl-baselines3-zoo style: one entry per env id.
# Keys: n_timesteps (budget in env steps, every candidate's steps counted), net_arch (hidden
# tanh layers), popsize (candidates a generation), sigma0 (initial step on every weight),
# episodes_per_generation, train_episodes (env: the env's own settings; random: draws from
# the held-out random set's ranges with training seeds), diagonal (separable CMA-ES, linear
# cost in the number of weights), env_kwargs (env settings), base (none | preview: residual
# learning), fitness (return | matched_time), episode_pool, action (accel: the MLP's output is
# the action; setpoint: it is a target speed over setpoint_kmh [lo, hi], tracked with time
# constant setpoint_tau_s), obs_fields (the MLP's inputs, a subset of the env's fields;
# setpoint only).
#
# Why these values: 12 order-one inputs and one action need few hidden units; 8 tanh units
# give 113 weights, few enough for CMA-ES to adapt within a 10-minute budget (about 100
# generations of 16 candidates on 2 cores). sigma0 0.5 moves the tanh units out of their
# linear range from the first generation without saturating them. The default v1 episode is
# deterministic, so one episode a generation is the exact fitness; `random` takes 4.
ridegym/SpeedBumps-v1:
  n_timesteps: !!float 2e5
  net_arch: [8]
  popsize: 16
  sigma0: 0.5
  episodes_per_generation: 1
  train_episodes: env
  diagonal: false

ridegym/SpeedBumps-v0:
  n_timesteps: !!float 2e5
  env_kwargs: {time_weight: 3.0}
  net_arch: [8]
  popsize: 16
  sigma0: 0.5
  episodes_per_generation: 1
  train_episodes: env
  diagonal: false
