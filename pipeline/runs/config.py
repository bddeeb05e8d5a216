"""A run's config beyond what the objects take: built-in options of a config group, a run moved to
another track, and the names and baselines that tables use. The YAML in ``conf/`` holds every value;
what is derived from it (E2E or residual, the observation size) comes from ``rl_env.factory``."""
from __future__ import annotations

from omegaconf import OmegaConf

from rl_env.factory import CONF_DIR, config_options, is_e2e


def group_config(group: str, name: str) -> dict:
    """A built-in option of a config group (``conf/<group>/<name>.yaml``) as a plain dict."""
    path = CONF_DIR / group / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"{group}={name!r} is not a built-in option; choose one of {config_options(group)}")
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)  # type: ignore[return-value]


def generated_track(spec: str) -> dict:
    """The track config of the generated circuit ``"SEED:LENGTH"``, as ``track=generated track.seed=SEED
    track.length=LENGTH`` composes it (its name from ``conf/track/generated.yaml``)."""
    seed, _, length = spec.partition(":")
    try:
        seed_n, length_m = int(seed), float(length)
    except ValueError:
        raise ValueError(f"{spec!r}: expected SEED:LENGTH, e.g. 11:250") from None
    node = OmegaConf.load(CONF_DIR / "track" / "generated.yaml")
    node.seed, node.length = seed_n, int(length_m) if length_m.is_integer() else length_m
    return OmegaConf.to_container(node, resolve=True)  # type: ignore[return-value]


def on_track(cfg: dict, track: str) -> dict:
    """The plain train config with its track replaced by the built-in ``track`` (unchanged if it is already there)."""
    if cfg["track"]["name"] == track:
        return cfg
    return {**cfg, "track": group_config("track", track)}


def baseline_config(cfg: dict) -> dict:
    """The base controller to compare with: the residual base, or MAP for end-to-end runs."""
    return group_config("controller", "map") if is_e2e(cfg) else cfg["controller"]


def policy_name(cfg: dict) -> str:
    """The trained policy's name in tables: RL-<base> or E2E."""
    return "E2E" if is_e2e(cfg) else f"RL-{cfg['controller']['name'].upper()}"
