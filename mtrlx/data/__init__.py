"""Data: the reward-free random collection the generative model learns from, its dataset file and
coverage measures (:mod:`mtrlx.data.collect`).

May import the shared modules, :mod:`mtrlx.worlds` and :mod:`mtrlx.env`.
"""
