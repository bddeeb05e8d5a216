"""The RL environment of the paper over the ``Car`` port: residual or end-to-end actions, the
observation, reward and terminals, the curricula and the recovery state machine (``env.py``), and
its construction from a config (``factory.py``).

Importing it registers the gymnasium ids ``f1tenth/Residual-v0`` and ``f1tenth/E2E-v0``
(``registration.py``; the env modules load only on ``gymnasium.make``)."""
import gymnasium as gym

for _id, _entry_point in (("f1tenth/Residual-v0", "rl_env.registration:make_residual_env"),
                          ("f1tenth/E2E-v0", "rl_env.registration:make_e2e_env")):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry_point)
