"""The agents: the paper's (``strl``, ``mtrl0``, ``mtrl-alpha``), the project's (``mtrl-info``, ``mtrl-bayes``)
and the references (``random``, ``oracle``, ``bayes``). Every agent is ``Agent(world, *, runs, seed,
**options)`` (:mod:`mtrlx.agents.base`); the registry (:mod:`mtrlx.registry`) names them.
"""
