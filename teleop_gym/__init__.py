# Package entry: version, and (once the env lands) the registration loop and ENV_IDS.
"""teleop_gym: delayed bilateral teleoperation as a Gymnasium environment."""

__version__ = "0.1.0"
