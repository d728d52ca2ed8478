# PPO hyperparameters, rl-baselines3-zoo style: env id -> config (role, optionally _variant).
# Reserved keys: n_timesteps, policy, env_kwargs (to gym.make), reward (baselines.common
# wrappers), eval (EvalCallback). Every other key goes to stable_baselines3.PPO(...).
# log_std_init < 0 starts with small exploratory residuals (the residual must not destabilise).

PredPDTeleop-Case2.1-v0:
  residual:
    n_timesteps: 30000
    policy: MlpPolicy
    env_kwargs: &residual_env
      backend: numpy
      agent_dt: 0.05
      duration: 15.0
      delay: {type: random, t_min: 0.2, t_max: 0.8, rate_max: 0.3}
      max_residual: [0.5, 0.25]
    reward: &residual_reward
      delay_free_weight: 1.0
      termination_penalty: 1.0
    eval: &eval
      eval_freq: 5000
      n_eval_episodes: 3
    n_steps: 1200
    batch_size: 100
    n_epochs: 10
    learning_rate: 0.0003
    gamma: 0.98
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
  residual_pd:
    n_timesteps: 30000
    policy: MlpPolicy
    env_kwargs:
      <<: *residual_env
      controller: pd
    reward: *residual_reward
    eval: *eval
    n_steps: 1200
    batch_size: 100
    n_epochs: 10
    learning_rate: 0.0003
    gamma: 0.98
    gae_lambda: 0.95
    policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}

PredPDTeleopReach-v0:
  operator:
    n_timesteps: 30000
    policy: MlpPolicy
    env_kwargs:
      backend: numpy
      agent_dt: 0.05
    reward:
      termination_penalty: 1.0
    eval: *eval
    n_steps: 1000
    batch_size: 100
    n_epochs: 10
    learning_rate: 0.0003
    gamma: 0.98
    gae_lambda: 0.95
    policy_kwargs: {net_arch: [64, 64], log_std_init: -0.5}

  # Trained on the batched engine (n_envs envs at once through gym.make_vec): a real budget,
  # 1M agent steps in minutes. n_steps is per env (64 envs x 64 = 4096 steps a rollout, as
  # large as 4 per-env rollouts); batch_size 1024 for that rollout; the rest as "operator".
  operator_engine:
    n_timesteps: 1000000
    n_envs: 64
    policy: MlpPolicy
    env_kwargs:
      backend: numpy
      agent_dt: 0.05
    reward:
      termination_penalty: 1.0
    eval: {eval_freq: 50000, n_eval_episodes: 5}
    n_steps: 64
    batch_size: 1024
    n_epochs: 10
    learning_rate: 0.0003
    gamma: 0.98
    gae_lambda: 0.95
    policy_kwargs: {net_arch: [64, 64], log_std_init: -0.5}

PredPDTeleopPress-v0:
  operator:
    n_timesteps: 50000
    policy: MlpPolicy
    env_kwargs:
      backend: numpy
      agent_dt: 0.05
    reward:
      termination_penalty: 1.0
    eval: *eval
    n_steps: 1000
    batch_size: 100
    n_epochs: 10
    learning_rate: 0.0003
    gamma: 0.98
    gae_lambda: 0.95
    policy_kwargs: {net_arch: [64, 64], log_std_init: -0.5}

