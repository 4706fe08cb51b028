# RLlib PPO hyperparameters for `ridegym-rl train --backend rllib` (RLlib's new API stack), one
# entry per env id, in RLlib's own names: the keys of PPOConfig.training() (lr, gamma, lambda_,
# clip_param, vf_clip_param, entropy_coeff, vf_loss_coeff, kl_coeff, use_kl_loss, grad_clip,
# train_batch_size_per_learner, minibatch_size, num_epochs), `model` (DefaultModelConfig:
# fcnet_hiddens, fcnet_activation, vf_share_layers), and ridegym's own n_timesteps (the default
# budget), num_envs_per_env_runner (the default of --envs-per-runner), normalize_obs (RLlib's
# MeanStdFilter connector), log_std_init (the initial log-std of the action distribution) and
# env_kwargs (env settings). `--hp key=value` overrides one key (dotted: model.fcnet_hiddens).
#
# The values are those of hyperparams/ppo.yml (the SB3 backend) written in RLlib's terms, so
# the two backends run the same algorithm: 2048 samples per update (SB3: 8 envs x 256 steps;
# here 2 env runners x 8 envs x 128 steps), minibatches of 256, 10 epochs, a 64x64 tanh MLP
# for the policy and another for the value, initial std e^-1 = 0.37, no KL penalty (SB3's PPO
# has none; RLlib's default is an adaptive one), the value loss unclipped (SB3's default;
# RLlib's vf_clip_param 10 would clip it), gradients clipped at a global norm of 0.5.
ridegym/SpeedBumps-v1:
  n_timesteps: !!float 2e5
  num_envs_per_env_runner: 8
  normalize_obs: true
  log_std_init: -1.0
  train_batch_size_per_learner: 2048
  minibatch_size: 256
  num_epochs: 10
  gamma: 0.999
  lambda_: 0.98
  lr: !!float 3e-4
  clip_param: 0.2
  vf_clip_param: !!float 1e6
  entropy_coeff: 0.0
  vf_loss_coeff: 0.5
  use_kl_loss: false
  kl_coeff: 0.0
  grad_clip: 0.5
  model:
    fcnet_hiddens: [64, 64]
    fcnet_activation: tanh
    vf_share_layers: false

# v0 as in ppo.yml (time weight 3, a smaller initial std); RLlib has no reward normalisation
# connector of SB3's kind, so v0's norm_reward has no counterpart here.
ridegym/SpeedBumps-v0:
  n_timesteps: !!float 2e5
  num_envs_per_env_runner: 8
  normalize_obs: true
  log_std_init: -1.5
  env_kwargs: {time_weight: 3.0}
  train_batch_size_per_learner: 2048
  minibatch_size: 256
  num_epochs: 10
  gamma: 0.98
  lambda_: 0.95
  lr: !!float 3e-4
  clip_param: 0.2
  vf_clip_param: !!float 1e6
  entropy_coeff: 0.0
  vf_loss_coeff: 0.5
  use_kl_loss: false
  kl_coeff: 0.0
  grad_clip: 0.5
  model:
    fcnet_hiddens: [64, 64]
    fcnet_activation: tanh
    vf_share_layers: false
