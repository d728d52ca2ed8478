# Compiled per-tick math (numba), shared by the per-env objects and the batched engine.
"""The per-tick math of the built-in pieces, written once and compiled with numba
(docs/design.md section 14).

Each kernel works on scalars and small arrays, so the per-env objects call it as a batch of
one (``AnalyticPlant.step`` calls :func:`teleop_gym.kernels.plant.step_env`) and the batched
engine calls it in a ``prange`` loop over environments: one implementation, no second copy
that could drift. Kernels are compiled on first use and cached on disk (``cache=True``).

The kernels: the analytic plant (joint stops, the soft wall with Coulomb friction), per env
and batched (:func:`teleop_gym.kernels.plant.step_batch`); the adaptive impedance layer
(:func:`teleop_gym.kernels.impedance.impedance_step`); the scripted operator, its references
and noise (:func:`teleop_gym.kernels.operator.torque`); a link of the channel, its delay
profiles, loss models, jitter and packet ring (:mod:`teleop_gym.kernels.channel`); and the
whole closed-loop tick of the built-in pieces (operator, halves, channel, plant, rewards) in
:mod:`teleop_gym.kernels.loop`, which the batched engine and the per-env system's compiled
tick both run (design section 15).
"""
