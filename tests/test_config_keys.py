"""Every key in conf/ is read by some code: a key that nothing reads makes its override silently do nothing.

The check is static, over the library's source (not the tests, not the benchmarks): a key counts as read
where its name appears as an access, ``.key`` (an attribute of a config node or of the dataclass the node
was turned into: ``from_mapping`` refuses a node whose keys are not the dataclass's fields), ``["key"]`` /
``get("key"`` (a plain mapping), or inside an interpolation ``${...}`` in conf/. Hydra's own nodes
(``defaults``, ``hydra``, the launcher configs) are Hydra's to read.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
LIBRARY = ("envs", "controllers", "rl_env", "collectors", "losses", "pipeline")
HYDRA_NODES = {"defaults", "hydra"}


def keys_of(node, prefix: str = ""):
    """(dotted path, key name) of every key under ``node``, intermediate nodes too."""
    if isinstance(node, DictConfig):
        for key in node.keys():
            if key in HYDRA_NODES:
                continue
            path = f"{prefix}.{key}" if prefix else str(key)
            yield path, str(key)
            yield from keys_of(node._get_node(key), path)
    elif isinstance(node, ListConfig):
        for item in node:
            yield from keys_of(item, prefix)


def unread_keys(conf: Path = CONF, library: tuple[str, ...] = LIBRARY) -> list[str]:
    source = "\n".join(p.read_text() for pkg in library for p in (ROOT / pkg).rglob("*.py"))
    files = [p for p in sorted(conf.rglob("*.yaml")) if "hydra" not in p.relative_to(conf).parts]
    yaml = "\n".join(p.read_text() for p in files)
    interpolations = " ".join(re.findall(r"\$\{[^}]*\}?", yaml))
    # A key picked by an interpolated name, ${references_by_seed.s${seed}}: every s* key of that node is read.
    dynamic = re.findall(r"([\w.]+)\.(\w*)\$\{", yaml)
    unread = []
    for file in files:
        for path, key in keys_of(OmegaConf.load(file)):
            k = re.escape(key)
            access = rf"\.{k}\b|\[\s*['\"]{k}['\"]\s*\]|get\(\s*['\"]{k}['\"]"
            parent = path.rpartition(".")[0]
            picked = any(parent == node and key.startswith(start) for node, start in dynamic)
            if not (re.search(access, source) or re.search(rf"\b{k}\b", interpolations) or picked):
                unread.append(f"{file.relative_to(conf)}: {path}")
    return unread


def test_every_config_key_is_read_by_some_code():
    assert unread_keys() == [], "keys that no code reads (remove them, or read them)"


def test_an_unread_key_is_found(tmp_path):
    """The check can fail: a key planted in a copy of conf/ is reported with its file and path."""
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    with open(conf / "train.yaml", "a") as f:
        f.write("\nsac_extra:\n  polyak_mode: soft\n")
    with open(conf / "controller" / "pp.yaml", "a") as f:
        f.write("\nlookahead_jitter: 0.1\n")
    assert unread_keys(conf) == ["controller/pp.yaml: lookahead_jitter", "train.yaml: sac_extra", "train.yaml: sac_extra.polyak_mode"]
