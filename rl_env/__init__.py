"""The RL environment of the paper over the ``Car`` port: residual or end-to-end actions, the
observation, reward and terminals, the curricula and the recovery state machine (``env.py``), and
its construction from a config (``factory.py``)."""
