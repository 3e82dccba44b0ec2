"""Which replica configurations an evaluation run uses."""

from __future__ import annotations

import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from model_export.datasets.store import ReplicaConfig, stored_stats


def select_configs(
    configs: list[ReplicaConfig], items_per_class: int | None, configs_per_item: int | None
) -> list[ReplicaConfig]:
    """The first ``items_per_class`` items of every class (by item id) and ``configs_per_item``
    of each item's configurations, evenly spread over them; None keeps all."""
    by_item: dict[str, list[ReplicaConfig]] = defaultdict(list)
    for c in configs:
        by_item[c.item_id].append(c)
    items_of: dict[str, list[str]] = defaultdict(list)
    for item_id in sorted(by_item):
        items_of[by_item[item_id][0].class_name].append(item_id)
    chosen: list[ReplicaConfig] = []
    for ids in items_of.values():
        for item_id in ids[:items_per_class]:
            own = sorted(by_item[item_id], key=lambda c: c.item_config)
            n = len(own) if configs_per_item is None else min(configs_per_item, len(own))
            # Evenly spread, so that a few configurations still cover grasp points and families.
            chosen += [own[int(j)] for j in np.linspace(0, len(own) - 1, n).round()]
    return sorted(chosen, key=lambda c: (c.dataset, c.index))


def stored_only(configs: list[ReplicaConfig], root: Path) -> list[ReplicaConfig]:
    """The configurations (of one dataset) whose mesh the store holds; warns about the rest."""
    if len({c.dataset for c in configs}) > 1:
        raise ValueError("stored_only takes the configurations of one dataset")
    stored = stored_stats(root, configs)
    kept = [c for c in configs if c.index in stored]
    if len(kept) < len(configs):
        warnings.warn(
            f"{len(configs) - len(kept)} of {len(configs)} {configs[0].dataset} configurations "
            f"are not in {root} yet and are left out",
            stacklevel=2,
        )
    return kept
