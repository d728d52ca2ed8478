# SAC hyperparameters, rl-baselines3-zoo style: env id -> config (role, optionally _variant).
# Reserved keys: n_timesteps, policy, env_kwargs (to gym.make), reward (baselines.common
# wrappers), eval (EvalCallback). Every other key goes to stable_baselines3.SAC(...).
# Budget: a few 10k steps on 2 shared CPU cores (numpy backend, 50 ms agent step, 15 s episodes).

PredPDTeleop-Case2.1-v0:
  residual:
    n_timesteps: 20000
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
    learning_rate: 0.0003
    buffer_size: 50000
    learning_starts: 1000
    batch_size: 256
    gamma: 0.98
    tau: 0.01
    train_freq: 1
    gradient_steps: 1
    policy_kwargs: {net_arch: [64, 64]}
  residual_pd:
    n_timesteps: 20000
    policy: MlpPolicy
    env_kwargs:
      <<: *residual_env
      controller: pd
    reward: *residual_reward
    eval: *eval
    learning_rate: 0.0003
    buffer_size: 50000
    learning_starts: 1000
    batch_size: 256
    gamma: 0.98
    tau: 0.01
    train_freq: 2
    gradient_steps: 1
    policy_kwargs: {net_arch: [64, 64]}

PredPDTeleopReach-v0:
  operator:
    n_timesteps: 20000
    policy: MlpPolicy
    env_kwargs:
      backend: numpy
      agent_dt: 0.05
    reward:
      termination_penalty: 1.0
    eval: *eval
    learning_rate: 0.0003
    buffer_size: 50000
    learning_starts: 1000
    batch_size: 256
    gamma: 0.98
    tau: 0.01
    train_freq: 2
    gradient_steps: 1
    policy_kwargs: {net_arch: [64, 64]}

PredPDTeleopPress-v0:
  operator:
    n_timesteps: 20000
    policy: MlpPolicy
    env_kwargs:
      backend: numpy
      agent_dt: 0.05
    reward:
      termination_penalty: 1.0
    eval: *eval
    learning_rate: 0.0003
    buffer_size: 50000
    learning_starts: 1000
    batch_size: 256
    gamma: 0.98
    tau: 0.01
    train_freq: 2
    gradient_steps: 1
    policy_kwargs: {net_arch: [64, 64]}
