"""Learned model-free baselines (optional extra ``[rl]``): SB3 VecEnv, training, agents."""
