# Learned policies with stable-baselines3: training, evaluation, shipped models (issue 7).
"""SB3 baselines for ``teleop_gym``: residual torques on top of the delayed controller and RL
operators, trained by :mod:`baselines.train`, evaluated by :mod:`baselines.evaluate`, loaded
by :mod:`baselines.policies` (``load_residual``, ``load_operator``, ``evaluate_policy_rows``).
"""
