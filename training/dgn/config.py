"""The training config file (``configs/*.toml``): reading it, overriding a value from the
command line, and what it says about the task (swarm sizes, observation layout, neighborhood
size).

Both trainers (``dgn.train``, ``dgn.imitate``), the export (``dgn.export``) and the tools
read their configs through here; this module imports nothing of the package.
"""

from __future__ import annotations

import tomllib


def load_config(path: str) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


def task_sizes(cfg: dict) -> list[int]:
    """The swarm sizes trained on: ``[task] agents`` (a list) or ``[task] n_agents``."""
    t = cfg["task"]
    return sorted(set(int(n) for n in t["agents"])) if "agents" in t else [int(t["n_agents"])]


def observation_of(cfg: dict) -> str:
    return cfg["task"].get("observation", "v1")


def neighborhood_of(cfg: dict) -> int:
    t = cfg["task"]
    if "neighborhood_size" in t:
        return int(t["neighborhood_size"])
    sizes = task_sizes(cfg)
    if len(sizes) != 1:
        raise ValueError("[task] neighborhood_size is needed when training on several swarm sizes")
    return sizes[0] + 2


def validation_sizes(cfg: dict) -> list[int]:
    return [int(n) for n in cfg["eval"].get("validation_sizes", [task_sizes(cfg)[0]])]


def apply_override(cfg: dict, item: str) -> None:
    """Sets ``SECTION.KEY=VALUE`` in ``cfg``; VALUE is read as TOML (``480``, ``0.5``,
    ``"v3"``, ``[3, 5]``). Only keys the config already has are accepted, so a typo fails."""
    path, sep, value = item.partition("=")
    section, dot, key = path.strip().partition(".")
    if not sep or not dot or not key:
        raise ValueError(f"--set {item!r}: expected SECTION.KEY=VALUE, e.g. imitation.max_rounds=480")
    if section not in cfg or key not in cfg[section]:
        known = ", ".join(f"{section}.{k}" for k in cfg.get(section, {})) or "sections " + ", ".join(cfg)
        raise ValueError(f"--set {item!r}: the config has no {path.strip()} (it has {known})")
    try:
        cfg[section][key] = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"--set {item!r}: {value.strip()!r} is not a TOML value ({e}); quote strings: key='\"v3\"'")
