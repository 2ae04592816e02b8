"""Learned model-free baselines (optional extra ``[rl]``).

``features`` (the observation as a vector), ``vecenv`` (an SB3 VecEnv over ``BatchedGridEnv``),
``train`` (SB3 PPO / RecurrentPPO, policy files), ``rl2_env`` and ``rl2`` (RL²: the project's own
GRU PPO loop), ``ppo_run`` (SB3 PPO as a resumable trainer), ``runs`` (a run to the end: experiment
file, evaluations, checkpoints, logs, resume), ``ckpt`` (pickle-free policy and checkpoint files),
``agents`` (``ppo``, ``recurrent-ppo``, ``rl2`` under the agent protocol).
"""
