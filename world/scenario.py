"""The run's scenario as the swarm's processes see it: the map from the run configuration."""

from __future__ import annotations


def gridmap_from_config(cfg: dict):
    """The run's map. A user's map travels in the configuration itself (``map_text``, ``map_rooms``),
    so a robot on another host, where the launcher's file does not exist, has the same cells and rooms."""
    import numpy as np

    from .maps import load_env, load_map_file, make_map, parse_map_text

    if cfg.get("map_text"):
        free = parse_map_text(cfg["map_text"], cfg.get("map_path") or "the run's map")
        rooms = np.asarray(cfg["map_rooms"], dtype=np.int32) if cfg.get("map_rooms") is not None else None
        return make_map(cfg.get("map_name") or "map", free, rooms)
    return load_map_file(cfg["map_path"]) if cfg.get("map_path") else load_env(cfg.get("env") or "E1")
